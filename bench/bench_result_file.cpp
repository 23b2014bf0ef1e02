// Benchmark (not a test): what writing the result file costs on table 9's largest case (1.49 M
// nodes), by storage choice (io::WriteOptions), and the CSV export beside it. The plate has no
// snapshots; a synthetic one (displacement = F, damage and both typings from the node kinds, D2 =
// |F_x|) stands in for a crack run's step of the same size. Prints one JSON document. Usage:
//   ccmpd_bench_result_file [SPEC.json] [--repeat N] [--dir DIR]
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include "bench_support.hpp"
#include "core/elapsed.hpp"
#include "io/csv_text.hpp"
#include "io/result_file.hpp"
#include "scenes/run.hpp"
#include "spec/spec.hpp"

using namespace ccmpd;

int main(int argc, char** argv) {
  std::string path = std::string(CCMPD_SOURCE_DIR) + "/jobs/plate2d/case_II_m8_delta_0p1875.json";
  std::string dir = std::filesystem::temp_directory_path() / "ccmpd-bench-result-file";
  int repeat = 3;
  for (int a = 1; a < argc; ++a) {
    const std::string arg = argv[a];
    if (arg == "--repeat" && a + 1 < argc) repeat = std::stoi(argv[++a]);
    else if (arg == "--dir" && a + 1 < argc) dir = argv[++a];
    else path = arg;
  }
  auto spec = bench::read_spec_file(path);
  if (!spec) {
    std::cerr << format_errors(spec.errors()) << "\n";
    return 2;
  }
  NullProgress quiet;
  auto r = run(*spec, quiet);
  if (!r) {
    std::cerr << format_errors(r.errors()) << "\n";
    return 1;
  }
  std::filesystem::create_directories(dir);
  const std::string h5 = dir + "/result.h5";
  nlohmann::json out;
  out["spec"] = path;
  out["nodes"] = r->nodes;
  out["run_total_s"] = r->timings.total_s;
  auto measure = [&](const Result& res, const io::WriteOptions& opt) {
    double best = 1e300;
    for (int k = 0; k < repeat; ++k) {
      std::filesystem::remove(h5);
      const auto t0 = Clock::now();
      auto ok = io::write_result_file(h5, res, *spec, opt);
      const double s = seconds_since(t0);
      if (!ok) {
        std::cerr << format_errors(ok.errors()) << "\n";
        std::exit(1);
      }
      best = std::fmin(best, s);
    }
    return nlohmann::json{{"node_deflate", opt.node_deflate}, {"snapshot_deflate", opt.snapshot_deflate}, {"best_s", best},
                          {"bytes", std::filesystem::file_size(h5)}};
  };
  for (int z : {0, 1, 4}) out["no_snapshot"].push_back(measure(*r, io::WriteOptions{1, z}));
  Result snap = *r;
  FieldSnapshot s;
  s.step = 1;
  s.load = 1.0;
  s.displacement = r->reactions;
  s.node_kind = r->node_kind;
  s.node_kind_scheme2 = r->node_kind;
  s.damage.resize(r->nodes);
  s.d2.resize(r->nodes);
  for (std::size_t p = 0; p < r->nodes; ++p) {
    s.damage[p] = r->node_kind[p] == 1 ? 0.25 : 0.0;
    s.d2[p] = std::fabs(r->reactions[2 * p]);
  }
  snap.snapshots.push_back(std::move(s));
  for (int z : {0, 1, 4}) out["one_snapshot"].push_back(measure(snap, io::WriteOptions{z, 1}));
  {
    double best = 1e300;
    std::size_t bytes = 0;
    for (int k = 0; k < repeat; ++k) {
      const auto t0 = Clock::now();
      const std::string csv = io::reactions_csv(r->coordinates, r->node_kind, r->reactions, 2);
      best = std::fmin(best, seconds_since(t0));
      bytes = csv.size();
    }
    out["reactions_csv_to_chars"] = {{"best_s", best}, {"bytes", bytes}};
  }
  std::filesystem::remove_all(dir);
  std::cout << out.dump(2) << std::endl;
  return 0;
}
