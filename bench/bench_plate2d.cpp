// Benchmark (not a test): table 9's largest case (case II, delta = 0.1875, m = 8, 1025 x 1451 nodes).
// Times the whole run() (what `ccmpd run` does), the matrix-free K u alone, and the CSR assembly of
// the same coupled K (row by row) with its SpMV; prints one JSON document. Usage:
//   ccmpd_bench_plate2d [SPEC.json] [--no-csr] [--repeat N]
#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>

#include "core/expression.hpp"
#include "scenes/plate2d.hpp"
#include "bench_support.hpp"
#include "scenes/run.hpp"
#include "spec/spec.hpp"

using namespace ccmpd;
using bench::peak_rss_mb;

int main(int argc, char** argv) {
  std::string path = std::string(CCMPD_SOURCE_DIR) + "/jobs/plate2d/case_II_m8_delta_0p1875.json";
  bool csr = true;
  int repeat = 3;
  for (int a = 1; a < argc; ++a) {
    const std::string arg = argv[a];
    if (arg == "--no-csr") csr = false;
    else if (arg == "--repeat" && a + 1 < argc) repeat = std::stoi(argv[++a]);
    else path = arg;
  }
  auto spec = bench::read_spec_file(path);
  if (!spec) {
    std::cerr << format_errors(spec.errors()) << "\n";
    return 2;
  }
  nlohmann::json out;
  out["spec"] = path;
  double best_run = 1e300, best_apply = 1e300;
  NullProgress quiet;
  for (int k = 0; k < repeat; ++k) {
    const auto t0 = Clock::now();
    auto r = run(*spec, quiet);
    const double s = seconds_since(t0);
    if (!r) {
      std::cerr << format_errors(r.errors()) << "\n";
      return 1;
    }
    best_run = std::fmin(best_run, s);
    best_apply = std::fmin(best_apply, r->timings.assemble_s);
    if (k == 0) {
      out["nodes"] = r->nodes;
      out["pd_nodes"] = r->pd_nodes;
      out["e_r"] = r->e_r;
      out["sum_F"] = r->sum_F;
      out["timings_first_run"] = to_json(*r, *spec)["timings"];
    }
  }
  out["run_s_best"] = best_run;
  out["apply_s_best"] = best_apply;
  out["peak_rss_mb_after_runs"] = peak_rss_mb();
  if (csr) {
    const auto model = plate2d::model_from_spec(*spec, plate2d::gamma_auto(spec->horizon, spec->dx, spec->pd_model.alpha));
    auto field = ExpressionField::compile(spec->displacement.u, spec->displacement.params);
    Eigen::VectorXd u(static_cast<Eigen::Index>(2 * model.nodes()));
    for (std::size_t p = 0; p < model.nodes(); ++p) {
      u[static_cast<Eigen::Index>(2 * p)] = field->value(0, model.x(p), model.y(p));
      u[static_cast<Eigen::Index>(2 * p + 1)] = field->value(1, model.x(p), model.y(p));
    }
    const auto t0 = Clock::now();
    const auto K = plate2d::assemble_stiffness(model);
    out["csr_assemble_s"] = seconds_since(t0);
    out["csr_nnz"] = K.nonZeros();
    out["csr_mb"] = (static_cast<double>(K.nonZeros()) * 12.0 + static_cast<double>(K.rows()) * 4.0) / 1048576.0;
    const auto t1 = Clock::now();
    Eigen::VectorXd F = K * u;
    out["csr_spmv_s"] = seconds_since(t1);
    const std::vector<double> uv(u.data(), u.data() + u.size());
    const auto Fm = plate2d::apply_stiffness(model, uv);
    double diff = 0, scale = 0;
    for (Eigen::Index k = 0; k < F.size(); ++k) {
      diff = std::fmax(diff, std::fabs(F[k] - Fm[static_cast<std::size_t>(k)]));
      scale = std::fmax(scale, std::fabs(F[k]));
    }
    out["csr_vs_matrix_free_max_rel_diff"] = diff / scale;
    out["peak_rss_mb_with_csr"] = peak_rss_mb();
  }
  if (csr) {
    // What first touch of fresh memory costs on this machine (it dominates a GB-sized assembly).
    const std::size_t n = std::size_t{1} << 26;  // 512 MiB of doubles
    const auto t0 = Clock::now();
    std::unique_ptr<double[]> buf(new double[n]);
    for (std::size_t k = 0; k < n; k += 512) buf[k] = 1.0;
    out["first_touch_s_per_gib"] = seconds_since(t0) * 2.0;
  }
  std::cout << out.dump(2) << "\n";
  return 0;
}
