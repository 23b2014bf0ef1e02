#include "jobs/worker.hpp"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <sstream>

#include "core/atomic_file.hpp"
#include "spec/spec.hpp"
#include "store/text_file.hpp"

namespace ccmpd::server {

json summarise_result(const json& r) {
  json s = json::object();
  for (const char* key : {"scene", "nodes", "pd_nodes", "horizon", "m", "dx", "sum_F", "sum_abs_F", "e_r",
                          "F_analytical", "gamma", "timings"}) {
    if (r.contains(key)) s[key] = r[key];
  }
  return s;
}

namespace {
// The per-node CSV files of --out (node, dim coordinates, kind, dim values): calls row(cells) for
// every data row; false on a malformed row or when row() returns false.
template <class Row>
bool for_each_node_row(const std::string& text, int dim, Row&& row) {
  std::istringstream in(text);
  std::string line;
  if (!std::getline(in, line)) return false;  // header
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    std::vector<std::string> cells;
    std::stringstream ls(line);
    std::string cell;
    while (std::getline(ls, cell, ',')) cells.push_back(cell);
    if (cells.size() != static_cast<std::size_t>(2 + 2 * dim)) return false;
    try {
      if (!row(cells)) return false;
    } catch (const std::exception&) {
      return false;
    }
  }
  return true;
}
}  // namespace

bool parse_reactions_csv(const std::string& text, int dim, std::vector<double>& coords, std::vector<double>& forces,
                         std::vector<int>& kind) {
  return for_each_node_row(text, dim, [&](const std::vector<std::string>& cells) {
    for (int k = 0; k < dim; ++k) coords.push_back(std::stod(cells[1 + k]));
    kind.push_back(cells[1 + dim] == "PD" ? 1 : 0);
    for (int k = 0; k < dim; ++k) forces.push_back(std::stod(cells[2 + dim + k]));
    return true;
  });
}

namespace {

/// out_of_balance.csv (node, coordinates, kind, B per component; only the nodes with b != 0) as a
/// dense n x dim map.
bool parse_out_of_balance_csv(const std::string& text, int dim, std::size_t n, std::vector<double>& b) {
  b.assign(n * static_cast<std::size_t>(dim), 0.0);
  return for_each_node_row(text, dim, [&](const std::vector<std::string>& cells) {
    const std::size_t node = std::stoul(cells[0]);
    if (node >= n) return false;
    for (int k = 0; k < dim; ++k) b[node * dim + k] = std::stod(cells[2 + dim + k]);
    return true;
  });
}


}  // namespace

ResultFile result_file_from_run(const json& result, const std::string& out_dir, const json& spec, const std::string& spec_hash) {
  ResultFile file;
  file.spec = spec;
  file.spec_hash = result.value("spec_sha256", spec_hash);
  file.code_version = result.value("code_version", std::string(code_version()));
  file.result = result;
  file.summary = summarise_result(result);
  file.dim = result.contains("sum_F") && result["sum_F"].is_array() ? static_cast<int>(result["sum_F"].size()) : 1;
  file.history = result.contains("history") && result["history"].is_array() ? result["history"] : json::array();
  const std::string csv = read_text(out_dir + "/reactions.csv");
  if (!csv.empty() && !parse_reactions_csv(csv, file.dim, file.coordinates, file.reactions, file.kind)) {
    file.coordinates.clear();
    file.reactions.clear();
    file.kind.clear();
  }
  // plate2d: the per-node out-of-balance map b (docs/plate2d.md), kept for the dashboard.
  const std::string oob = read_text(out_dir + "/out_of_balance.csv");
  if (!oob.empty() && !file.kind.empty() && !parse_out_of_balance_csv(oob, file.dim, file.kind.size(), file.out_of_balance))
    file.out_of_balance.clear();
  return file;
}

namespace {

std::string last_lines(const std::string& text, std::size_t n) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '[') continue;  // progress lines
    lines.push_back(line);
  }
  std::string out;
  for (std::size_t i = lines.size() > n ? lines.size() - n : 0; i < lines.size(); ++i) out += (out.empty() ? "" : "\n") + lines[i];
  return out;
}

/// Heartbeats the lease and forwards progress while the child runs.
class LeaseWatcher final : public ChildWatcher {
 public:
  LeaseWatcher(Store& store, const Claim& claim, const WorkerConfig& config, const std::atomic<bool>& stopping)
      : store_(store), claim_(claim), config_(config), stopping_(stopping) {}
  void on_stderr_line(const std::string& line) override {
    double f = 0;
    std::string stage;
    if (parse_progress_line(line, f, stage)) { fraction_ = f; stage_ = stage; dirty_ = true; }
  }
  bool keep_going() override {
    if (stopping_.load()) return false;
    const auto now = std::chrono::steady_clock::now();
    if (now - last_ >= std::chrono::duration<double>(config_.heartbeat_s) || (dirty_ && now - last_ > std::chrono::milliseconds(250))) {
      last_ = now;
      dirty_ = false;
      try {
        lost_ = !store_.heartbeat(claim_, config_.lease_s, fraction_, stage_);
      } catch (const std::exception&) {
        // The store is briefly unavailable: keep running; the lease has slack.
      }
    }
    return !lost_;
  }
  bool lost() const { return lost_; }

 private:
  Store& store_;
  const Claim& claim_;
  const WorkerConfig& config_;
  const std::atomic<bool>& stopping_;
  double fraction_ = 0.0;
  std::string stage_ = "running";
  bool dirty_ = false;
  bool lost_ = false;
  std::chrono::steady_clock::time_point last_ = std::chrono::steady_clock::now();
};

RunStats stats_of(const ChildResult& r) {
  RunStats s;
  s.wall_s = r.wall_s;
  s.cpu_s = r.cpu_s;
  s.max_rss_kb = r.max_rss_kb;
  s.exit_code = r.exit_code;
  s.signal = r.signal;
  return s;
}

}  // namespace

namespace {

std::string signal_name(int sig) {
  const char* abbrev = ::sigabbrev_np(sig);  // glibc 2.32: "KILL"
  return abbrev ? std::string("SIG") + abbrev : std::string(strsignal(sig));
}

/// An allocation failed in the child: the engine's "out of memory" (ErrorKind::resource) exit, or
/// a std::bad_alloc that escaped (terminate, SIGABRT).
bool allocation_failed(const ChildResult& r) {
  if (r.err_tail.find("std::bad_alloc") != std::string::npos) return true;
  return r.signal == 0 && r.exit_code == exit_code(ErrorKind::resource) && r.err_tail.find("out of memory") != std::string::npos;
}

}  // namespace

bool transient_failure(const ChildResult& r) {
  if (!r.started || r.timed_out || r.output_overflow || r.stopped) return false;
  switch (r.signal) {
    case SIGKILL: case SIGTERM: case SIGINT: case SIGHUP: case SIGQUIT: return !allocation_failed(r);
    default: return false;
  }
}

bool transient_io_error(const std::string& reason) {
  for (int err : {ENOSPC, EIO, EDQUOT})
    if (reason.find(std::strerror(err)) != std::string::npos) return true;
  return false;
}

std::string describe_failure(const ChildResult& r, const Limits& limits) {
  const std::string tail = last_lines(r.err_tail, 6);
  if (!r.started) return "could not start the engine: " + r.start_error;
  if (r.timed_out) return "wall-time limit of " + std::to_string(limits.wall_s) + " s exceeded; killed";
  if (r.output_overflow) return "the engine printed more than the output limit; killed";
  const std::string memory = allocation_failed(r) && limits.memory_bytes > 0
                                 ? "; an allocation failed under the memory limit (RLIMIT_AS) of " +
                                       std::to_string(limits.memory_bytes >> 20) + " MiB"
                                 : "";
  if (r.signal != 0) {
    std::string what = "killed by signal " + std::to_string(r.signal) + " (" + signal_name(r.signal) + ")";
    if (r.signal == SIGXCPU) what += ": CPU-time limit exceeded";
    return what + memory + (tail.empty() ? "" : ": " + tail);
  }
  // The engine's exit status says what kind of error ended it (exit_code(ErrorKind)).
  if (r.exit_code == exit_code(ErrorKind::invalid_spec)) return "invalid spec: " + tail;
  if (r.exit_code == exit_code(ErrorKind::resource)) return "refused (resources)" + memory + ": " + tail;
  return "run failed (exit " + std::to_string(r.exit_code) + ")" + memory + ": " + tail;
}

ExecOutcome JobExecutor::fail_or_retry(const Claim& claim, const std::string& error, const RunStats& stats, bool transient) {
  if (!transient) {
    store_.fail(claim, error, stats);
    return ExecOutcome::failed;
  }
  const double backoff = std::min(300.0, config_.retry_backoff_s * std::pow(2.0, std::max(0, claim.attempt - 1)));
  switch (store_.retry_or_fail(claim, error, stats, backoff)) {
    case RetryResult::requeued: return ExecOutcome::retried;
    case RetryResult::failed: return ExecOutcome::failed;
    case RetryResult::lost: break;
  }
  return ExecOutcome::lost;
}

int requested_ranks(const json& spec) {
  if (!spec.is_object() || !spec.contains("resources") || !spec["resources"].is_object()) return 1;
  const json& r = spec["resources"];
  return r.contains("ranks") && r["ranks"].is_number_integer() ? std::max(1, r["ranks"].get<int>()) : 1;
}

std::string ranks_refusal(int ranks, const MpiLaunch& mpi) {
  if (ranks <= mpi.cores || mpi.oversubscribe) return {};
  return "resources.ranks " + std::to_string(ranks) + " exceeds the " + std::to_string(mpi.cores) +
         " cores of this server (ccmpd serve --oversubscribe allows more ranks than cores)";
}

std::vector<std::string> engine_command(const std::string& engine, const std::string& spec_path, const std::string& out_dir, int ranks,
                                        const MpiLaunch& mpi) {
  std::vector<std::string> argv;
  if (ranks > 1) {
    argv = {mpi.mpirun, "-n", std::to_string(ranks)};
    if (ranks > mpi.cores) argv.push_back("--oversubscribe");
  }
  for (const std::string& a : {engine, std::string("run"), spec_path, std::string("--out"), out_dir}) argv.push_back(a);
  return argv;
}

ExecOutcome JobExecutor::execute(const Claim& claim, const std::atomic<bool>& stopping) {
  namespace fs = std::filesystem;
  const std::string dir = config_.work_dir + "/j" + std::to_string(claim.job_id) + ".a" + std::to_string(claim.attempt);
  std::error_code ec;
  fs::remove_all(dir, ec);
  fs::create_directories(dir, ec);
  const std::string spec_path = dir + "/spec.json";
  if (auto written = write_file_atomic(spec_path, claim.spec.dump(2) + "\n"); !written) {
    const std::string why = written.errors().front().reason;
    fs::remove_all(dir, ec);
    return fail_or_retry(claim, why, {}, transient_io_error(why));
  }
  const int ranks = requested_ranks(claim.spec);
  if (const std::string refused = ranks_refusal(ranks, config_.mpi); !refused.empty()) {
    fs::remove_all(dir, ec);
    return fail_or_retry(claim, refused, {}, false);
  }
  LaunchSpec launch;
  launch.argv = engine_command(config_.engine, spec_path, dir + "/out", ranks, config_.mpi);
  launch.env = {"OMP_NUM_THREADS=" + std::to_string(std::max(1, config_.threads_per_job))};
  launch.limits = config_.limits;
  LeaseWatcher watcher(store_, claim, config_, stopping);
  const ChildResult child = launcher_.run(launch, watcher);
  const RunStats stats = stats_of(child);
  auto cleanup = [&]() { fs::remove_all(dir, ec); };

  if (stopping.load() && child.stopped) {
    store_.release(claim, "worker shutting down");
    cleanup();
    return ExecOutcome::released;
  }
  if (watcher.lost() || child.stopped) {
    cleanup();
    return ExecOutcome::lost;
  }
  const bool exited_ok = child.started && child.signal == 0 && child.exit_code == 0 && !child.timed_out &&
                         !child.output_overflow;
  if (!exited_ok) {
    cleanup();
    return fail_or_retry(claim, describe_failure(child, config_.limits), stats, transient_failure(child));
  }
  json result = json::parse(child.out, nullptr, false);
  if (result.is_discarded() || !result.is_object()) {
    store_.fail(claim, "the engine's output is not a JSON document", stats);
    cleanup();
    return ExecOutcome::failed;
  }
  ResultFile file = result_file_from_run(result, dir + "/out", claim.spec, claim.spec_hash);
  file.job_id = claim.job_id;
  file.attempt = claim.attempt;
  file.stats = stats;
  auto written = writer_.write(file);
  if (!written) {
    const std::string why = "cannot store the result: " + format_errors(written.errors());
    cleanup();
    return fail_or_retry(claim, why, stats, transient_io_error(why));
  }
  ResultRecord record;
  record.summary = file.summary;
  record.result = result;
  record.h5_path = *written;
  record.stats = stats;
  record.history = file.history;
  const bool stored = store_.complete(claim, record);
  if (!stored) writer_.discard(*written);  // lease lost meanwhile: the file is not this job's result
  cleanup();
  return stored ? ExecOutcome::succeeded : ExecOutcome::lost;
}

WorkerPool::WorkerPool(std::string db_path, Launcher& launcher, ResultWriter& writer, const Clock& clock,
                       WorkerConfig config, int workers, std::string owner_prefix)
    : db_path_(std::move(db_path)), launcher_(launcher), writer_(writer), clock_(clock), config_(std::move(config)),
      workers_(std::max(1, workers)), owner_prefix_(std::move(owner_prefix)) {}

WorkerPool::~WorkerPool() { stop(); }

void WorkerPool::start() {
  stopping_ = false;
  for (int i = 0; i < workers_; ++i) threads_.emplace_back([this, i] { work(i); });
  threads_.emplace_back([this] { reap(); });
}

void WorkerPool::stop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  for (auto& t : threads_)
    if (t.joinable()) t.join();
  threads_.clear();
}

void WorkerPool::notify() { wake_.notify_all(); }

void WorkerPool::work(int index) {
  auto opened = Store::open(db_path_, clock_);
  if (!opened) {
    std::fprintf(stderr, "ccmpd: worker %d: %s\n", index, format_errors(opened.errors()).c_str());
    return;
  }
  Store& store = **opened;
  JobExecutor executor(store, launcher_, writer_, clock_, config_);
  const std::string owner = owner_prefix_ + "/w" + std::to_string(index);
  while (!stopping_.load()) {
    std::optional<Claim> claim;
    try {
      claim = store.claim(owner, config_.lease_s);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "ccmpd: worker %d: claim: %s\n", index, e.what());
    }
    if (!claim) {
      std::unique_lock lock(mutex_);
      wake_.wait_for(lock, std::chrono::milliseconds(500), [this] { return stopping_.load(); });
      continue;
    }
    ++running_;
    try {
      executor.execute(*claim, stopping_);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "ccmpd: worker %d: job %lld: %s\n", index, static_cast<long long>(claim->job_id), e.what());
    }
    --running_;
  }
}

void WorkerPool::reap() {
  auto opened = Store::open(db_path_, clock_);
  if (!opened) return;
  Store& store = **opened;
  while (!stopping_.load()) {
    try {
      if (store.requeue_expired() > 0) wake_.notify_all();
    } catch (const std::exception& e) {
      std::fprintf(stderr, "ccmpd: reaper: %s\n", e.what());
    }
    std::unique_lock lock(mutex_);
    wake_.wait_for(lock, std::chrono::milliseconds(1000), [this] { return stopping_.load(); });
  }
}

}  // namespace ccmpd::server
