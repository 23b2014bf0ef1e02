#pragma once
// Workers: claim a job from the store, run it in a child process (`ccmpd run SPEC --out DIR`),
// heartbeat the lease while it runs (progress comes from the child's "[ 30%] stage" lines), then
// write the HDF5 file and mark the job succeeded in one transaction. A lost lease (cancel, or the
// lease expired and the job went to another worker) kills the child and stores nothing.
#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "store/clock.hpp"
#include "store/h5_result.hpp"
#include "jobs/launcher.hpp"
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
  double retry_backoff_s = 2.0; // a retried job waits this long before its 2nd attempt, twice that before its 3rd, ...
  MpiLaunch mpi;               // jobs with resources.ranks > 1
};

/// True for a failure another attempt may not repeat: the child was killed by a signal that came
/// from outside (SIGKILL, SIGTERM, SIGINT, SIGHUP, SIGQUIT: an operator, the OOM killer), not by its
/// own fault (SIGSEGV, SIGABRT: the engine is deterministic) nor by one of our limits.
bool transient_failure(const ChildResult& r);

/// True when an I/O error's text names ENOSPC, EIO or EDQUOT (the disk, not the job).
bool transient_io_error(const std::string& reason);

/// The summary kept in the store and shown in study listings: e_r, sum_F, sum_abs_F, F_analytical,
/// nodes, pd_nodes, horizon, m, dx, gamma, timings.
json summarise_result(const json& result);

/// reactions.csv (node, coordinates, kind, F components) back into per-node arrays.
bool parse_reactions_csv(const std::string& text, int dim, std::vector<double>& coords, std::vector<double>& forces,
                         std::vector<int>& kind);

/// The stored form of one engine run: `result` (the engine's JSON) plus the per-node files of its
/// --out directory (reactions.csv, out_of_balance.csv). Job id, attempt and stats are the caller's.
/// Shared by the local workers and the Slurm executor.
ResultFile result_file_from_run(const json& result, const std::string& out_dir, const json& spec, const std::string& spec_hash);

/// Why a child run failed, as stored in the job's error: could not start, a limit, a signal, or its
/// exit status read with exit_code(ErrorKind) ("invalid spec: ...", "refused (resources): ...",
/// "run failed (exit 1): ..."), followed by its last stderr lines (progress lines left out). A signal
/// reads "killed by signal 9 (SIGKILL)"; the RLIMIT_AS limit is named only when an allocation
/// failed (the engine's "out of memory" exit, or an uncaught std::bad_alloc).
/// Shared by the local workers and the Slurm tasks.
std::string describe_failure(const ChildResult& r, const Limits& limits);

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
