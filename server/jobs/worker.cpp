#include "jobs/worker.hpp"

#include <cstdlib>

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

namespace {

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

}  // namespace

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
  EngineAttempt attempt;
  attempt.job_id = claim.job_id;
  attempt.attempt = claim.attempt;
  attempt.out_dir = dir + "/out";
  attempt.launch.argv = engine_command(config_.engine, spec_path, attempt.out_dir, ranks, config_.mpi);
  attempt.launch.env = job_environment(config_.threads_per_job, std::getenv("GLIBC_TUNABLES"));
  attempt.launch.limits = config_.limits;
  attempt.launch.nice = config_.job_nice;
  LeaseWatcher watcher(store_, claim, config_, stopping);
  const AttemptResult run = run_engine_attempt(launcher_, watcher, writer_, attempt);
  auto cleanup = [&]() { fs::remove_all(dir, ec); };
  using Kind = AttemptResult::Kind;

  if (stopping.load() && run.kind == Kind::stopped) {
    store_.release(claim, "worker shutting down");
    cleanup();
    return ExecOutcome::released;
  }
  if (watcher.lost() || run.kind == Kind::stopped) {
    if (run.kind == Kind::stored) writer_.discard(run.path);  // not this job's result any more
    cleanup();
    return ExecOutcome::lost;
  }
  if (run.kind != Kind::stored) {
    cleanup();
    return fail_or_retry(claim, run.error, run.stats, run.transient);
  }
  ResultRecord record;
  record.summary = summarise_result(run.result);
  record.result = run.result;
  record.h5_path = run.path;
  record.stats = run.stats;
  record.history = run.result.contains("history") && run.result["history"].is_array() ? run.result["history"] : json::array();
  const bool stored = store_.complete(claim, record);
  if (!stored) writer_.discard(run.path);  // lease lost meanwhile: the file is not this job's result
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
