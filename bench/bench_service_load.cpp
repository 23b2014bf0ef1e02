// Load on `ccmpd serve` while a study runs: P pollers (threads) GET a study's status for D seconds,
// each over one keep-alive connection or a new connection per request. Prints per run the
// requests, p50/p99/max latency and the requests that timed out (no answer within 2 s).
//
//   ccmpd_bench_service_load [CCMPD_BINARY] [--pollers 50] [--seconds 10] [--http-threads N] [--accept-threads N]
//                            [--workers 1] [--job-nice 10] [--idle] [--refine 20000] [--poll PATH]
//
// The server is started as a child on a temporary data directory (--workers jobs at once, each
// table 3 point on a finer grid, so that the study is running throughout).
#include <httplib.h>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;

struct Figures {
  std::size_t requests = 0, timeouts = 0, errors = 0;
  double p50_ms = 0, p99_ms = 0, max_ms = 0;
};

Figures poll(int port, const std::string& path, int pollers, double seconds, bool keep_alive) {
  std::vector<std::vector<double>> latencies(static_cast<std::size_t>(pollers));
  std::vector<std::size_t> timeouts(static_cast<std::size_t>(pollers), 0), errors(static_cast<std::size_t>(pollers), 0);
  std::vector<std::thread> threads;
  const auto end = Clock::now() + std::chrono::duration<double>(seconds);
  for (int i = 0; i < pollers; ++i) {
    threads.emplace_back([&, i] {
      httplib::Client c("127.0.0.1", port);
      c.set_keep_alive(keep_alive);
      c.set_connection_timeout(2, 0);
      c.set_read_timeout(2, 0);
      while (Clock::now() < end) {
        const auto t0 = Clock::now();
        auto r = c.Get(path.c_str());
        const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
        if (!r) {
          if (r.error() == httplib::Error::Read || r.error() == httplib::Error::Connection) ++timeouts[i];
          else ++errors[i];
        } else if (r->status != 200) {
          ++errors[i];
        } else {
          latencies[i].push_back(ms);
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(100));  // a dashboard-like poller: 10 per second
      }
    });
  }
  for (auto& t : threads) t.join();
  Figures f;
  std::vector<double> all;
  for (int i = 0; i < pollers; ++i) {
    all.insert(all.end(), latencies[i].begin(), latencies[i].end());
    f.timeouts += timeouts[i];
    f.errors += errors[i];
  }
  f.requests = all.size() + f.timeouts + f.errors;
  std::sort(all.begin(), all.end());
  if (!all.empty()) {
    f.p50_ms = all[all.size() / 2];
    f.p99_ms = all[std::min(all.size() - 1, all.size() * 99 / 100)];
    f.max_ms = all.back();
  }
  return f;
}

}  // namespace

int main(int argc, char** argv) {
  std::string binary = argc > 1 && argv[1][0] != '-' ? argv[1] : std::string(CCMPD_BINARY);
  int pollers = 50, threads = 64, workers = 1, job_nice = 10, accept_threads = 0;  // 0: the server's default
  double seconds = 10;
  double refine = 20000;  // --refine: dx = 1/refine (20000: about 0.25 s a job)
  bool idle = false;
  std::string poll_path;  // --poll: another path to poll (default: the study's first page)
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::printf("usage: ccmpd_bench_service_load [CCMPD_BINARY] [--pollers 50] [--seconds 10] [--http-threads 64]\n"
                  "         [--accept-threads N (passed as --http-accept-threads; default: the server's)]\n"
                  "         [--workers 1] [--job-nice 10] [--idle] [--refine 20000] [--poll PATH (default: the study's first page)]\n");
      return 0;
    }
    if (i == 1 && a[0] != '-') continue;  // the binary
    if (a == "--idle") { idle = true; continue; }
    if (i + 1 >= argc || a[0] != '-') {
      std::fprintf(stderr, "ccmpd_bench_service_load: unknown or incomplete option %s (see --help)\n", a.c_str());
      return 2;
    }
    if (a == "--accept-threads") accept_threads = std::atoi(argv[++i]);
    else if (a == "--pollers") pollers = std::atoi(argv[++i]);
    else if (a == "--seconds") seconds = std::atof(argv[++i]);
    else if (a == "--http-threads") threads = std::atoi(argv[++i]);
    else if (a == "--workers") workers = std::atoi(argv[++i]);
    else if (a == "--job-nice") job_nice = std::atoi(argv[++i]);
    else if (a == "--refine") refine = std::atof(argv[++i]);
    else if (a == "--poll") poll_path = argv[++i];
    else {
      std::fprintf(stderr, "ccmpd_bench_service_load: unknown option %s (see --help)\n", a.c_str());
      return 2;
    }
  }
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / ("ccmpd-load-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string port_file = (dir / "port").string();
  const pid_t server = ::fork();
  if (server == 0) {
    std::freopen((dir / "server.log").c_str(), "w", stderr);
    const std::string t = std::to_string(threads), w = std::to_string(workers), n = std::to_string(job_nice),
                      a = std::to_string(accept_threads), data = (dir / "data").string();
    std::vector<const char*> args{binary.c_str(), "serve", "--data", data.c_str(), "--port", "0", "--port-file", port_file.c_str(),
                                  "--workers", w.c_str(), "--http-threads", t.c_str(), "--job-nice", n.c_str()};
    if (accept_threads > 0) args.insert(args.end(), {"--http-accept-threads", a.c_str()});
    args.push_back(nullptr);
    ::execv(binary.c_str(), const_cast<char* const*>(args.data()));
    ::_exit(127);
  }
  int port = 0;
  for (int i = 0; i < 600 && port == 0; ++i) {
    std::ifstream in(port_file);
    in >> port;
    if (port == 0) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (port == 0) {
    std::fprintf(stderr, "the server did not start (see %s)\n", (dir / "server.log").c_str());
    ::kill(server, SIGKILL);
    return 1;
  }
  // Table 3's case (e) on fine grids.
  std::ifstream study_file(std::string(CCMPD_SOURCE_DIR) + "/jobs/studies/table3.json");
  std::stringstream text;
  text << study_file.rdbuf();
  json study = json::parse(text.str());
  // 200 points at dx about 1/20000 (each a second or two of work): the workers are busy for the
  // whole measurement, however many there are.
  json dxs = json::array(), ms = json::array();
  // --idle: a one-point study that is done at once, for the latency of the server and pollers alone.
  const int count = idle ? 1 : 200;
  for (int i = 0; i < count; ++i) {
    dxs.push_back((1.0 + i / 1000.0) / refine);
    ms.push_back(3);
  }
  study["sweep"] = {{"/grid/dx", dxs}, {"/m", ms}};
  httplib::Client c("127.0.0.1", port);
  auto r = c.Post("/v1/studies", study.dump(), "application/json");
  if (!r || r->status != 202) {
    std::fprintf(stderr, "study not accepted: %s\n", r ? r->body.c_str() : "no answer");
    ::kill(server, SIGKILL);
    return 1;
  }
  // Pollers read the first page of the study (its counts are always whole), as the dashboard does.
  const std::string study_page = r->get_header_value("Location") + "?limit=20";
  const std::string path = poll_path.empty() ? study_page : poll_path;
  std::this_thread::sleep_for(std::chrono::seconds(1));
  std::printf("server: --http-threads %d, --http-accept-threads %s, %d worker(s) at --job-nice %d running %s; %d pollers, %.0f s each, 10 GETs/s per poller, 2 s time-out\n",
              threads, accept_threads > 0 ? std::to_string(accept_threads).c_str() : "(default)", workers, job_nice, path.c_str(), pollers, seconds);
  std::printf("%-22s %9s %9s %9s %9s %9s %7s\n", "connections", "requests", "p50 ms", "p99 ms", "max ms", "timeouts", "errors");
  for (const bool keep_alive : {true, false}) {
    const Figures f = poll(port, path, pollers, seconds, keep_alive);
    auto now = c.Get(study_page.c_str());
    const std::string counts = now && now->status == 200 ? json::parse(now->body)["counts"].dump() : std::string("?");
    std::printf("%-22s %9zu %9.2f %9.2f %9.2f %9zu %7zu   study afterwards: %s\n", keep_alive ? "keep-alive" : "new per request",
                f.requests, f.p50_ms, f.p99_ms, f.max_ms, f.timeouts, f.errors, counts.c_str());
  }
  ::kill(server, SIGTERM);
  int st = 0;
  ::waitpid(server, &st, 0);
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return 0;
}
