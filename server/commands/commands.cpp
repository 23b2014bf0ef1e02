#include "commands/commands.hpp"

#include <CLI/CLI.hpp>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <thread>

#include "store/clock.hpp"
#include "core/atomic_file.hpp"
#include "store/h5_result.hpp"
#include "http/http.hpp"
#include "jobs/launcher.hpp"
#include "studies/report.hpp"
#include "studies/service.hpp"
#include "jobs/slurm_executor.hpp"
#include "spec/spec.hpp"
#include "store/store.hpp"
#include "store/text_file.hpp"
#include "jobs/worker.hpp"

namespace ccmpd::server {

namespace {

constexpr int exit_ok = 0, exit_failed = 1, exit_invalid = 2, exit_refused = 3;

struct CommonOptions {
  std::string data = "./ccmpd-data";
  int workers = 1;
  double lease_s = 10.0;
  double job_timeout_s = 3600.0;
  double job_memory_mb = 8192.0;
  int threads_per_job = 1;
  int job_nice = 10;
  int max_attempts = 3;
  double retry_backoff_s = 2.0;
  bool oversubscribe = false;
  std::string mpirun = "mpirun";

  void add(CLI::App* cmd) {
    cmd->add_option("--data", data, "data directory (SQLite store, HDF5 results)")->capture_default_str();
    cmd->add_option("--workers", workers, "jobs run at once, each in its own child process")->capture_default_str()
        ->check(CLI::Range(1, 256));
    cmd->add_option("--lease-seconds", lease_s, "job lease; a job whose worker stops heartbeating is requeued after this")
        ->capture_default_str()->check(CLI::Range(1.0, 86400.0));
    cmd->add_option("--job-timeout", job_timeout_s, "wall-time limit per job in seconds (the child is killed)")
        ->capture_default_str()->check(CLI::Range(0.1, 1e7));
    cmd->add_option("--job-memory-mb", job_memory_mb, "address-space limit per job child (MiB, RLIMIT_AS)")
        ->capture_default_str()->check(CLI::Range(16.0, 1e7));
    cmd->add_option("--threads-per-job", threads_per_job, "OMP_NUM_THREADS of each job")->capture_default_str()
        ->check(CLI::Range(1, 256));
    cmd->add_option("--job-nice", job_nice,
                    "niceness of each job child (0: the server's own): the HTTP server and its pollers keep their CPU share while jobs run")
        ->capture_default_str()->check(CLI::Range(0, 19));
    cmd->add_option("--max-attempts", max_attempts,
                    "attempts of a new job: a child killed from outside (SIGKILL, SIGTERM), ENOSPC/EIO or an expired lease is retried")
        ->capture_default_str()->check(CLI::Range(1, 100));
    cmd->add_flag("--oversubscribe", oversubscribe,
                  "let a job ask for more MPI ranks (resources.ranks) than this machine has cores (mpirun --oversubscribe)");
    cmd->add_option("--mpirun", mpirun, "the MPI launcher of jobs with resources.ranks > 1")->capture_default_str();
    cmd->add_option("--retry-backoff", retry_backoff_s, "seconds before the 2nd attempt of a retried job (doubled for each further one)")
        ->capture_default_str()->check(CLI::Range(0.0, 3600.0));
  }

  WorkerConfig worker_config(const DataDir& dir) const {
    WorkerConfig c;
    c.work_dir = dir.work_dir();
    c.engine = self_executable();
    c.lease_s = lease_s;
    c.heartbeat_s = std::min(1.0, lease_s / 4.0);
    c.limits.wall_s = job_timeout_s;
    c.limits.cpu_s = job_timeout_s * threads_per_job + 5.0;
    c.limits.memory_bytes = static_cast<std::size_t>(job_memory_mb * 1024.0 * 1024.0);
#if defined(__SANITIZE_ADDRESS__)
    c.limits.memory_bytes = 0;  // ASan reserves terabytes of address space: RLIMIT_AS would stop every child
#endif
    c.threads_per_job = threads_per_job;
    c.job_nice = job_nice;
    c.retry_backoff_s = retry_backoff_s;
    c.mpi.mpirun = find_executable(mpirun);
    c.mpi.cores = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
    c.mpi.oversubscribe = oversubscribe;
    return c;
  }
};

std::string owner_prefix() {
  char host[256] = "host";
  ::gethostname(host, sizeof host - 1);
  const auto t = std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
  return std::string(host) + ":" + std::to_string(::getpid()) + ":" + std::to_string(t);
}

int print_errors(const std::vector<Error>& errors, const std::string& what) {
  for (const auto& e : errors) {
    // Errors of the data directory and the machine name no document: one plain line.
    if (e.pointer.empty() && (e.kind == ErrorKind::io || e.kind == ErrorKind::resource))
      std::fprintf(stderr, "ccmpd: %s: %s\n", what.c_str(), e.reason.c_str());
    else
      std::fprintf(stderr, "ccmpd: %s: %s: %s\n", what.c_str(), e.pointer.empty() ? "(document)" : e.pointer.c_str(), e.reason.c_str());
  }
  return errors.empty() ? exit_failed : exit_code(errors.front().kind);
}

/// Everything a running service instance holds, in dependency order.
struct Instance {
  std::unique_ptr<DataDir> dir;
  SystemClock clock;
  std::unique_ptr<Store> store;
  PosixLauncher launcher;
  std::unique_ptr<Hdf5ResultWriter> writer;
  std::unique_ptr<WorkerPool> pool;
  std::string owner;

  /// Opens DIR (exclusively), recovers from a previous process, starts the workers.
  std::vector<Error> open(const CommonOptions& o) {
    auto d = DataDir::open(o.data);
    if (!d) return d.errors();
    dir = std::move(*d);
    dir->clean_scratch();
    auto s = Store::open(dir->db_path(), clock);
    if (!s) return s.errors();
    store = std::move(*s);
    // A store that opens but cannot be written (a full disk, say) is refused here in one line.
    if (const std::string why = store->write_probe(); !why.empty())
      return {Error{"", "the store " + dir->db_path() + " cannot be written: " + why, ErrorKind::io}};
    try {
      recover(o);
    } catch (const std::exception& e) {
      return {Error{"", std::string("cannot recover the data directory: ") + e.what(), ErrorKind::io}};
    }
    return {};
  }

  void recover(const CommonOptions& o) {
    dir->remove_orphan_results(store->result_paths());
    owner = owner_prefix();
    // The lock proves no other process works on DIR: leases of earlier owners are over.
    const int expired = store->expire_foreign_leases(owner);
    const int requeued = store->requeue_expired();
    if (expired > 0 || requeued > 0)
      std::fprintf(stderr, "ccmpd: recovered %d interrupted job(s) from a previous run (requeued)\n", requeued);
    writer = std::make_unique<Hdf5ResultWriter>(dir->results_dir());
    pool = std::make_unique<WorkerPool>(dir->db_path(), launcher, *writer, clock, o.worker_config(*dir), o.workers, owner);
  }
};

class Commands final : public ServiceCommands {
 public:
  explicit Commands(CLI::App& app) {
    serve_ = app.add_subcommand("serve", "Run the study service: HTTP API (cpp-httplib), SQLite job store, HDF5 results");
    serve_->add_option("--port", port_, "TCP port (0: any free port; see --port-file)")->capture_default_str()
        ->check(CLI::Range(0, 65535));
    serve_->add_option("--bind", bind_, "address to listen on")->capture_default_str();
    serve_->add_option("--token-file", token_file_, "file holding a bearer token; POST endpoints then need Authorization: Bearer");
    serve_->add_option("--max-body", max_body_, "largest request body in bytes")->capture_default_str();
    serve_->add_option("--port-file", port_file_, "write the bound port into this file once listening");
    serve_->add_option("--http-threads", http_threads_,
                       "connection threads: each open connection (a slow or idle keep-alive client too) holds one while it is read")
        ->capture_default_str()->check(CLI::Range(4, 4096));
    serve_->add_option("--http-accept-threads", http_accept_threads_,
                       "threads accepting new connections (they share the --http-threads pool)")
        ->capture_default_str()->check(CLI::Range(1, 16));
    serve_->add_option("--http-read-timeout", http_read_timeout_,
                       "seconds a connection may send nothing (request line, headers, body) before it is closed")
        ->capture_default_str()->check(CLI::Range(0.1, 3600.0));
    serve_->add_option("--keep-alive-timeout", keep_alive_timeout_, "seconds an idle keep-alive connection stays open")
        ->capture_default_str()->check(CLI::Range(1, 3600));
    serve_->add_option("--keep-alive-max", keep_alive_max_, "requests per connection before the server closes it")
        ->capture_default_str()->check(CLI::Range(1, 100000));
    serve_common_.add(serve_);
    serve_->add_option("--executor", executor_, "where jobs run: local child processes, or Slurm job arrays (docs/nightly.md)")
        ->capture_default_str()->check(CLI::IsMember({"local", "slurm"}));
    slurm_.add(serve_);

    study_ = app.add_subcommand("study", "Run a study (base spec + sweep) on local workers without a server; prints the report");
    study_->add_option("study", study_path_, "study file (JSON: base, sweep, mode)")->required();
    study_->add_option("--format", format_, "report format")->capture_default_str()->check(CLI::IsMember({"json", "csv"}));
    study_->add_flag("--force", force_, "run every point again even if an equal job already succeeded in DIR");
    study_->add_flag("--retry-failed", retry_failed_, "run the failed points of an earlier run of this study again (only those)");
    study_->add_flag("-q,--quiet", quiet_, "no progress bar");
    study_common_.add(study_);
  }

  bool selected() const override { return serve_->parsed() || study_->parsed(); }

  int run() override { return serve_->parsed() ? serve() : study(); }

 private:
  int serve() {
    HttpConfig http;
    http.bind = bind_;
    http.port = port_;
    http.max_body = max_body_;
    http.threads = http_threads_;
    http.accept_threads = http_accept_threads_;
    http.read_timeout_s = http_read_timeout_;
    http.write_timeout_s = http_read_timeout_;
    http.keep_alive_timeout_s = keep_alive_timeout_;
    http.keep_alive_max = keep_alive_max_;
    http.max_attempts = serve_common_.max_attempts;
    if (!token_file_.empty()) {
      const auto text = read_file(token_file_);
      std::string token = text.value_or(std::string());
      while (!token.empty() && std::isspace(static_cast<unsigned char>(token.back()))) token.pop_back();
      while (!token.empty() && std::isspace(static_cast<unsigned char>(token.front()))) token.erase(token.begin());
      if (!text || token.empty()) {
        std::fprintf(stderr, "ccmpd: serve: cannot read a token from %s\n", token_file_.c_str());
        return exit_invalid;
      }
      http.token = token;
    }
    if (http.token.empty() && bind_ != "127.0.0.1" && bind_ != "localhost" && bind_ != "::1")
      std::fprintf(stderr, "ccmpd: warning: listening on %s without --token-file: anyone who can reach it can submit jobs\n",
                   bind_.c_str());

    // SIGINT/SIGTERM are taken by one thread (sigwait); every other thread, and so every child
    // started by a worker before it resets its mask, has them blocked.
    sigset_t stop_signals;
    sigemptyset(&stop_signals);
    sigaddset(&stop_signals, SIGINT);
    sigaddset(&stop_signals, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
    ::signal(SIGPIPE, SIG_IGN);

    Instance inst;
    if (auto errors = inst.open(serve_common_); !errors.empty()) return print_errors(errors, "serve");
    http.db_path = inst.dir->db_path();
    // --executor slurm: job arrays instead of the local worker pool (which then never starts).
    std::unique_ptr<CommandSlurmClient> slurm_client;
    std::unique_ptr<SlurmExecutor> slurm;
    if (executor_ == "slurm") {
      SlurmConfig sc;
      sc.shared_dir = slurm_.shared_dir.empty() ? inst.dir->path() + "/slurm" : slurm_.shared_dir;
      sc.results_dir = inst.dir->results_dir();
      sc.engine = self_executable();
      sc.chunk_size = slurm_.chunk_size;
      sc.max_parallel = slurm_.max_parallel;
      sc.poll_s = slurm_.poll_s;
      sc.grace_s = slurm_.grace_s;
      sc.lease_s = std::max(serve_common_.lease_s, 4.0 * slurm_.poll_s + 10.0);
      sc.threads_per_job = serve_common_.threads_per_job;
      sc.time_limit_s = serve_common_.job_timeout_s;
      sc.memory_mb = serve_common_.job_memory_mb;
      sc.partition = slurm_.partition;
      sc.extra_args = slurm_.extra_args;
      sc.srun = slurm_.bin_dir.empty() ? find_executable("srun") : slurm_.bin_dir + "/srun";
      sc.mpi_type = slurm_.mpi_type;
      slurm_client = std::make_unique<CommandSlurmClient>(inst.launcher, slurm_.bin_dir);
      slurm = std::make_unique<SlurmExecutor>(inst.dir->db_path(), *slurm_client, inst.clock, sc, inst.owner);
      if (const int n = slurm->recover(); n > 0) std::fprintf(stderr, "ccmpd: slurm: cancelled %d array(s) of a previous run\n", n);
    }
    HttpService service(*inst.store, http, [&inst, &slurm] { if (slurm) slurm->notify(); else inst.pool->notify(); },
                        serve_common_.workers);
    const int port = service.bind();
    if (port < 0) {
      std::fprintf(stderr, "ccmpd: serve: cannot listen on %s:%d\n", bind_.c_str(), port_);
      return exit_refused;
    }
    if (slurm) slurm->start();
    else inst.pool->start();
    if (!port_file_.empty()) {
      if (auto written = write_file_atomic(port_file_, std::to_string(port) + "\n"); !written)
        std::fprintf(stderr, "ccmpd: serve: %s\n", written.errors().front().reason.c_str());
    }
    std::fprintf(stderr, "ccmpd: serving http://%s:%d/v1 (data %s, %d worker(s), code %s)\n", bind_.c_str(), port,
                 inst.dir->path().c_str(), serve_common_.workers, code_version());
    std::atomic<bool> signalled{false};
    std::thread signals([&] {
      int sig = 0;
      sigwait(&stop_signals, &sig);
      signalled = true;
      std::fprintf(stderr, "ccmpd: signal %d: stopping (running jobs go back to the queue)\n", sig);
      service.stop();
    });
    const bool ok = service.listen();
    // listen() can end without a signal (socket error): wake the signal thread.
    if (!signalled.load()) pthread_kill(signals.native_handle(), SIGTERM);
    signals.join();
    if (slurm) slurm->stop();
    inst.pool->stop();
    return ok ? exit_ok : exit_failed;
  }

  int study() {
    const auto text = read_file(study_path_);
    if (!text) {
      std::fprintf(stderr, "ccmpd: study: cannot read %s\n", study_path_.c_str());
      return exit_invalid;
    }
    const json doc = json::parse(*text, nullptr, false);
    if (doc.is_discarded()) {
      std::fprintf(stderr, "ccmpd: study: %s is not valid JSON\n", study_path_.c_str());
      return exit_invalid;
    }
    ::signal(SIGPIPE, SIG_IGN);
    Instance inst;
    if (auto errors = inst.open(study_common_); !errors.empty()) return print_errors(errors, "study");
    auto submitted = submit_study(*inst.store, doc, force_, study_common_.max_attempts);
    if (!submitted) return print_errors(submitted.errors(), "invalid study " + study_path_);
    const auto id = submitted->id;
    if (retry_failed_ && submitted->existing) {
      const int n = inst.store->retry_failed_points(id, study_common_.max_attempts);
      if (!quiet_) std::fprintf(stderr, "ccmpd: study: running %d failed point(s) again\n", n);
    }
    inst.pool->start();
    const bool tty = ::isatty(2) == 1;
    std::string last_line;
    auto last_print = std::chrono::steady_clock::now() - std::chrono::hours(1);
    while (true) {
      const auto points = inst.store->study_points(id);
      int done = 0, failed = 0, running = 0, cancelled = 0;
      double partial = 0.0;
      for (const auto& p : points) {
        switch (p.job.status) {
          case JobStatus::succeeded: ++done; break;
          case JobStatus::failed: ++failed; break;
          case JobStatus::cancelled: ++cancelled; break;
          case JobStatus::running: ++running; partial += p.job.progress; break;
          case JobStatus::queued: break;
        }
      }
      const int total = static_cast<int>(points.size());
      const int finished = done + failed + cancelled;
      if (!quiet_) {
        const double frac = total ? (finished + partial) / total : 1.0;
        const int width = 30, fill = static_cast<int>(frac * width + 0.5);
        char line[256];
        std::snprintf(line, sizeof line, "[%s%s] %3.0f%%  %d/%d done, %d failed, %d running",
                      std::string(static_cast<std::size_t>(fill), '#').c_str(),
                      std::string(static_cast<std::size_t>(width - fill), '.').c_str(), 100.0 * frac, done, total, failed,
                      running);
        const auto now = std::chrono::steady_clock::now();
        if (tty) {
          std::fprintf(stderr, "\r%s", line);
          std::fflush(stderr);
        } else if (std::string(line) != last_line && (now - last_print > std::chrono::seconds(2) || finished == total)) {
          std::fprintf(stderr, "%s\n", line);
          last_print = now;
        }
        last_line = line;
      }
      if (finished == total) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    if (!quiet_ && tty) std::fprintf(stderr, "\n");
    inst.pool->stop();
    auto study = inst.store->study(id);
    const json report = study_report(*study, inst.store->study_points(id));
    if (format_ == "csv") std::cout << report_csv(report);
    else std::cout << report.dump(2) << std::endl;
    for (const auto& fit : report["convergence"]) {
      if (quiet_) break;
      std::fprintf(stderr, "ccmpd: at m = %s the fitted order of sum_F in delta is %s (theory %d)\n",
                   fit["m"].dump().c_str(), fit["slope"].dump().c_str(), fit["theory"].get<int>());
    }
    if (report.contains("trade_off") && !quiet_) {
      auto line = [](const char* kind, const json& p) {
        std::fprintf(stderr, "ccmpd: trade-off %s %s (point %d): e_r after cracking mean %s, max %s; %s PD nodes; %s s\n", kind,
                     p["label"].get<std::string>().c_str(), p["point"].get<int>(), p["e_r_mean"].dump().c_str(),
                     p["e_r_max"].dump().c_str(), p["pd_nodes"].dump().c_str(), p["wall_s"].dump().c_str());
      };
      for (const auto& p : report["trade_off"]["points"]) line("point", p);
      for (const auto& r : report["trade_off"]["references"]) line("reference", r);
    }
    const int ok = report["counts"].value(to_string(JobStatus::succeeded), 0);
    return ok == static_cast<int>(report["points"].size()) ? exit_ok : exit_failed;
  }

  CLI::App* serve_ = nullptr;
  CLI::App* study_ = nullptr;
  int port_ = 8080;
  std::string bind_ = "127.0.0.1";
  std::string token_file_, port_file_;
  std::size_t max_body_ = 4u << 20;
  CommonOptions serve_common_, study_common_;
  std::string executor_ = "local";
  SlurmOptions slurm_;
  std::string study_path_, format_ = "json";
  bool force_ = false, quiet_ = false, retry_failed_ = false;
  int http_threads_ = 64, keep_alive_timeout_ = 5, keep_alive_max_ = 100;
  int http_accept_threads_ = HttpConfig{}.accept_threads;
  double http_read_timeout_ = 5.0;
};

}  // namespace

std::unique_ptr<ServiceCommands> register_service_commands(CLI::App& app) { return std::make_unique<Commands>(app); }

}  // namespace ccmpd::server
