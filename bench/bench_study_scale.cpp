// Large studies: where the time of a 10,000-point submit goes, and what a large study costs over
// HTTP (docs/benchmarks.md, "Large studies").
//
//   ccmpd_bench_study_scale [CCMPD_BINARY] [--points 10000,100000] [--repeat 3] [--no-http]
//
// The base is table 3's at a 20000x finer grid (600,001 nodes, a run of seconds), /material/E swept.
// 1. In process, per stage, for a zip of N equal values and of N distinct values: parse the body
//    text, expand the sweep, check each point (the schema alone, then the whole parse_spec), hash
//    the resolved specs, store the study (one transaction); then prepare_study + Store::submit_study
//    as the service runs them; the first 100 points and the counts, all points, the report; and the
//    store's spec bytes.
// 2. Over HTTP, `ccmpd serve` (1 worker, running the points one by one: a study in progress) on a
//    temporary data directory, for each N, distinct values: POST /v1/studies; GET
//    /v1/studies/{id}?limit=100, the whole GET /v1/studies/{id}, GET .../report (each the best of
//    3); POST .../cancel.
#include <httplib.h>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "scenes/run.hpp"
#include "spec/spec.hpp"
#include "store/clock.hpp"
#include "store/store.hpp"
#include "studies/report.hpp"
#include "studies/sweep.hpp"

namespace {

using Steady = std::chrono::steady_clock;
using nlohmann::json;
namespace fs = std::filesystem;

double since(Steady::time_point t0) { return std::chrono::duration<double>(Steady::now() - t0).count(); }

json read_json_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return json::parse(text.str());
}

// Table 3's base as one zip over /material/E of n values: all 1 (equal) or 1 + i/n (distinct).
json study_of(std::size_t n, bool distinct, double dx_scale) {
  json study = read_json_file(std::string(CCMPD_SOURCE_DIR) + "/jobs/studies/table3.json");
  study["base"]["grid"]["dx"] = study["base"]["grid"]["dx"].get<double>() / dx_scale;
  json values = json::array();
  for (std::size_t i = 0; i < n; ++i) values.push_back(distinct ? 1.0 + static_cast<double>(i) / static_cast<double>(n) : 1.0);
  study["name"] = "scale-" + std::to_string(n) + (distinct ? "-distinct" : "-equal");
  study["sweep"] = {{"/material/E", values}};
  return study;
}

void stages(std::size_t n, bool distinct, int repeat) {
  const json study = study_of(n, distinct, 20000.0);
  const std::string text = study.dump();
  double t_parse = 1e300, t_expand = 1e300, t_schema = 1e300, t_check = 1e300, t_hash = 1e300, t_store = 1e300,
         t_prepare = 1e300, t_submit = 1e300, t_page = 1e300, t_points = 1e300, t_report = 1e300, t_cancel = 1e300;
  ccmpd::server::SpecStorage storage;
  for (int r = 0; r < repeat; ++r) {
    auto t0 = Steady::now();
    const json doc = json::parse(text);
    t_parse = std::min(t_parse, since(t0));
    t0 = Steady::now();
    auto points = ccmpd::server::expand_sweep(doc);
    t_expand = std::min(t_expand, since(t0));
    if (!points) { std::fprintf(stderr, "expand: %s\n", points.errors().front().reason.c_str()); std::exit(1); }
    t0 = Steady::now();
    for (const auto& p : *points) (void)ccmpd::schema_errors(p.spec);
    t_schema = std::min(t_schema, since(t0));
    std::vector<ccmpd::Spec> specs;
    t0 = Steady::now();
    for (const auto& p : *points) specs.push_back(*ccmpd::parse_spec(p.spec));
    t_check = std::min(t_check, since(t0));
    std::vector<ccmpd::server::StudyPointInput> inputs;
    t0 = Steady::now();
    for (std::size_t i = 0; i < specs.size(); ++i)
      inputs.push_back({(*points)[i].values, {ccmpd::spec_hash(specs[i]), specs[i].doc, specs[i].scene}});
    t_hash = std::min(t_hash, since(t0));
    const fs::path dir = fs::temp_directory_path() / ("ccmpd-scale-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    ccmpd::server::SystemClock clock;
    {
      auto store = ccmpd::server::Store::open((dir / "a.sqlite").string(), clock);
      t0 = Steady::now();
      (*store)->submit_study("stages", doc, "zip", inputs, true);
      t_store = std::min(t_store, since(t0));
    }
    {
      auto store = ccmpd::server::Store::open((dir / "b.sqlite").string(), clock);
      t0 = Steady::now();
      auto prepared = ccmpd::server::prepare_study(doc);
      t_prepare = std::min(t_prepare, since(t0));
      t0 = Steady::now();
      const auto submitted = (*store)->submit_study(prepared->hash, doc, prepared->mode, prepared->points, true);
      t_submit = std::min(t_submit, since(t0));
      storage = (*store)->spec_storage();
      t0 = Steady::now();
      (void)(*store)->study_points(submitted.id, 0, 100);
      (void)(*store)->study_counts(submitted.id);
      t_page = std::min(t_page, since(t0));
      t0 = Steady::now();
      const auto all = (*store)->study_points(submitted.id);
      t_points = std::min(t_points, since(t0));
      t0 = Steady::now();
      (void)ccmpd::server::study_report(*(*store)->study(submitted.id), all).dump();
      t_report = std::min(t_report, since(t0));
      t0 = Steady::now();
      (void)(*store)->cancel_study(submitted.id);
      t_cancel = std::min(t_cancel, since(t0));
    }
    fs::remove_all(dir);
  }
  std::printf("%7zu %-9s %8.3f %8.3f %8.3f %8.3f %8.3f %8.3f | %8.3f %8.3f | %8.3f %8.3f %8.3f %8.3f | %lld jobs, %lld full, %lld base(s): %.1f KB patches + %.1f KB bases\n",
              n, distinct ? "distinct" : "equal", t_parse, t_expand, t_schema, t_check, t_hash, t_store, t_prepare, t_submit,
              t_page, t_points, t_report, t_cancel,
              static_cast<long long>(storage.jobs), static_cast<long long>(storage.full_specs), static_cast<long long>(storage.bases),
              static_cast<double>(storage.job_spec_bytes) / 1e3, static_cast<double>(storage.base_bytes) / 1e3);
}

struct Server {
  pid_t pid = -1;
  int port = 0;
  fs::path dir;
};

Server start_server(const std::string& binary) {
  Server s;
  s.dir = fs::temp_directory_path() / ("ccmpd-scale-http-" + std::to_string(::getpid()));
  fs::remove_all(s.dir);
  fs::create_directories(s.dir);
  const std::string port_file = (s.dir / "port").string();
  s.pid = ::fork();
  if (s.pid == 0) {
    std::freopen((s.dir / "server.log").c_str(), "w", stderr);
    ::execl(binary.c_str(), binary.c_str(), "serve", "--data", (s.dir / "data").c_str(), "--port", "0", "--port-file",
            port_file.c_str(), "--workers", "1", static_cast<char*>(nullptr));
    ::_exit(127);
  }
  for (int i = 0; i < 600 && s.port == 0; ++i) {
    std::ifstream in(port_file);
    in >> s.port;
    if (s.port == 0) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return s;
}

void over_http(Server& server, std::size_t n) {
  httplib::Client c("127.0.0.1", server.port);
  c.set_read_timeout(600, 0);
  c.set_write_timeout(600, 0);
  const std::string body = study_of(n, true, 20000.0).dump();
  auto t0 = Steady::now();
  auto r = c.Post("/v1/studies", body, "application/json");
  const double t_submit = since(t0);
  if (!r || r->status != 202) {
    const std::string detail = r ? json::parse(r->body, nullptr, false).value("detail", r->body.substr(0, 200)) : "no answer";
    std::printf("%7zu  POST %.3f s -> %d: %s\n", n, t_submit, r ? r->status : 0, detail.substr(0, 160).c_str());
    return;
  }
  const std::string path = r->get_header_value("Location");
  // The best of 3: the first answer after a submit shares the cores with the worker's new child.
  auto timed_get = [&](const std::string& target, std::size_t* bytes) {
    double best = 1e300;
    for (int k = 0; k < 3; ++k) {
      const auto t = Steady::now();
      auto g = c.Get(target.c_str());
      best = std::min(best, since(t));
      if (!g || g->status != 200) std::fprintf(stderr, "GET %s: %d\n", target.c_str(), g ? g->status : 0);
      *bytes = g ? g->body.size() : 0;
    }
    return best;
  };
  std::size_t b_page = 0, b_whole = 0, b_report = 0;
  const double t_page = timed_get(path + "?limit=100", &b_page);
  const double t_whole = timed_get(path, &b_whole);
  const double t_report = timed_get(path + "/report", &b_report);
  t0 = Steady::now();
  auto cancel = c.Post((path + "/cancel").c_str(), "", "application/json");
  const double t_cancel = since(t0);
  const std::string cancelled = cancel && cancel->status < 300 ? json::parse(cancel->body).dump() : std::string("failed");
  std::printf("%7zu  POST %.3f s (%.1f KB) | GET ?limit=100 %.3f s (%.1f KB) | GET whole %.3f s (%.1f MB) | report %.3f s (%.1f MB) | cancel %.3f s %s\n",
              n, t_submit, static_cast<double>(body.size()) / 1e3, t_page, static_cast<double>(b_page) / 1e3, t_whole,
              static_cast<double>(b_whole) / 1e6, t_report, static_cast<double>(b_report) / 1e6, t_cancel, cancelled.c_str());
}

}  // namespace

int main(int argc, char** argv) {
  std::string binary = argc > 1 && argv[1][0] != '-' ? argv[1] : std::string(CCMPD_BINARY);
  std::vector<std::size_t> sizes = {10000, 100000};
  int repeat = 3;
  bool http = true;
  for (int i = 1; i < argc; ++i)
    if (std::string(argv[i]) == "--no-http") http = false;
  for (int i = 1; i + 1 < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--points") {
      sizes.clear();
      std::stringstream list(argv[++i]);
      for (std::string item; std::getline(list, item, ',');) sizes.push_back(std::stoul(item));
    } else if (a == "--repeat") {
      repeat = std::max(1, std::atoi(argv[++i]));
    }
  }
  std::printf("in process, seconds (best of %d): parse expand schema check hash store | prepare_study submit_study | "
              "100 points + counts, all points, report, cancel\n", repeat);
  for (const std::size_t n : sizes)
    if (n <= 10000)
      for (const bool distinct : {false, true}) stages(n, distinct, repeat);
  if (!http) return 0;
  Server server = start_server(binary);
  if (server.port == 0) {
    std::fprintf(stderr, "the server did not start (see %s)\n", (server.dir / "server.log").c_str());
    ::kill(server.pid, SIGKILL);
    return 1;
  }
  std::printf("over HTTP (ccmpd serve, 1 worker busy on the first point), distinct values:\n");
  for (const std::size_t n : sizes) over_http(server, n);
  ::kill(server.pid, SIGTERM);
  int st = 0;
  ::waitpid(server.pid, &st, 0);
  std::error_code ec;
  fs::remove_all(server.dir, ec);
  return 0;
}
