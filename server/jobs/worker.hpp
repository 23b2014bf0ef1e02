#pragma once
// Workers: claim a job from the store, run it in a child process (`ccmpd run SPEC --out DIR`,
// run_engine_attempt), heartbeat the lease while it runs (progress comes from the child's
// "[ 30%] stage" lines), then adopt the engine's result.h5 and mark the job succeeded. A lost lease (cancel, or the
// lease expired and the job went to another worker) kills the child and stores nothing.
#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "jobs/attempt.hpp"
#include "jobs/launcher.hpp"
#include "store/clock.hpp"
#include "store/h5_result.hpp"
#include "store/store.hpp"

namespace ccmpd::server {

/// How a job with resources.ranks > 1 starts: `mpirun -n ranks ENGINE run ...` on this machine,
/// refused when it asks for more ranks than `cores` unless `oversubscribe`.
struct MpiLaunch {
  std::string mpirun = "mpirun";  // resolved on PATH when it has no '/'
  int cores = 1;                  // this machine's cores (std::thread::hardware_concurrency)
  bool oversubscribe = false;     // allow more ranks than cores (mpirun --oversubscribe)
};

/// The MPI ranks a job spec asks for (resources.ranks, default 1).
int requested_ranks(const json& spec);

/// Why this machine will not start `ranks` ranks (empty: it will).
std::string ranks_refusal(int ranks, const MpiLaunch& mpi);

/// The child's command line: `ENGINE run SPEC --out OUT`, behind `mpirun -n ranks` when ranks > 1.
std::vector<std::string> engine_command(const std::string& engine, const std::string& spec_path, const std::string& out_dir, int ranks,
                                        const MpiLaunch& mpi);

struct WorkerConfig {
  std::string work_dir;        // per-attempt scratch directories
  std::string engine;          // the ccmpd executable the children run
  double lease_s = 30.0;
  double heartbeat_s = 1.0;
  Limits limits{3600.0, 0.0, std::size_t(8) << 30};
  int threads_per_job = 1;     // OMP_NUM_THREADS of the children
  int job_nice = 0;            // niceness of the children (ccmpd serve/study: --job-nice, default 10)
  double retry_backoff_s = 2.0; // a retried job waits this long before its 2nd attempt, twice that before its 3rd, ...
  MpiLaunch mpi;               // jobs with resources.ranks > 1
};

/// retried: a transient failure (transient_failure, transient_io_error) with attempts left; the job
/// is queued again behind a backoff.
enum class ExecOutcome { succeeded, failed, lost, released, retried };

/// Runs one claimed job to its end.
class JobExecutor {
 public:
  JobExecutor(Store& store, Launcher& launcher, ResultWriter& writer, const Clock& clock, WorkerConfig config)
      : store_(store), launcher_(launcher), writer_(writer), clock_(clock), config_(std::move(config)) {}
  ExecOutcome execute(const Claim& claim, const std::atomic<bool>& stopping);

 private:
  Store& store_;
  Launcher& launcher_;
  ResultWriter& writer_;
  const Clock& clock_;
  WorkerConfig config_;
  ExecOutcome fail_or_retry(const Claim& claim, const std::string& error, const RunStats& stats, bool transient);
};

/// N worker threads, each with its own store connection, plus a reaper that requeues jobs whose
/// lease expired.
class WorkerPool {
 public:
  WorkerPool(std::string db_path, Launcher& launcher, ResultWriter& writer, const Clock& clock, WorkerConfig config,
             int workers, std::string owner_prefix);
  ~WorkerPool();
  void start();
  /// Kills running children, gives their jobs back to the queue, joins the threads.
  void stop();
  /// Wakes idle workers (a job was submitted).
  void notify();
  int running() const { return running_.load(); }
  int size() const { return workers_; }

 private:
  void work(int index);
  void reap();

  std::string db_path_;
  Launcher& launcher_;
  ResultWriter& writer_;
  const Clock& clock_;
  WorkerConfig config_;
  int workers_;
  std::string owner_prefix_;
  std::atomic<bool> stopping_{false};
  std::atomic<int> running_{0};
  std::mutex mutex_;
  std::condition_variable wake_;
  std::vector<std::thread> threads_;
};

}  // namespace ccmpd::server
