#pragma once
// The Slurm executor: `ccmpd serve --executor slurm` claims queued jobs in chunks and
// submits each chunk as one job array (`sbatch --array=0-N%K`). A manifest in a shared directory
// lists the chunk's tasks; task SLURM_ARRAY_TASK_ID runs `ccmpd slurm-task MANIFEST`, which runs
// `ccmpd run` in a child, writes the HDF5 result file and then a done marker (JSON, written to a
// temporary name and renamed) into the shared directory. Compute nodes never open the SQLite
// database: the server follows the array with squeue (scontrol when squeue has forgotten it),
// heartbeats the leases of its tasks, ingests done markers (moves the HDF5 file into DIR/results
// and completes the job in one transaction), cancels tasks of cancelled jobs with scancel, and
// fails tasks that Slurm ended without a marker.
//
// sbatch/squeue/scontrol/scancel are behind SlurmClient so that unit tests use a fake.
#include <atomic>
#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "store/clock.hpp"
#include "core/error.hpp"
#include "jobs/launcher.hpp"
#include "store/store.hpp"

namespace CLI {
class App;
}

namespace ccmpd::server {

/// The scheduler seam.
class SlurmClient {
 public:
  virtual ~SlurmClient() = default;
  /// sbatch --parsable --array=ARRAY ARGS... SCRIPT; returns the array's job id.
  virtual Outcome<std::string> submit(const std::string& script, const std::string& array,
                                      const std::vector<std::string>& args) = 0;
  /// Task index -> Slurm state (PENDING, RUNNING, COMPLETED, FAILED, CANCELLED, TIMEOUT, ...) of
  /// the tasks Slurm still knows. Tasks it has forgotten are absent.
  virtual Outcome<std::map<int, std::string>> states(const std::string& job_id) = 0;
  /// scancel JOB_TASK (task >= 0) or the whole array (task < 0).
  virtual Outcome<bool> cancel(const std::string& job_id, int task) = 0;
};

/// The real commands, run through a Launcher (so they have a time limit and never hang the server).
class CommandSlurmClient final : public SlurmClient {
 public:
  CommandSlurmClient(Launcher& launcher, std::string bin_dir = "", double timeout_s = 60.0)
      : launcher_(launcher), bin_dir_(std::move(bin_dir)), timeout_s_(timeout_s) {}
  Outcome<std::string> submit(const std::string& script, const std::string& array,
                              const std::vector<std::string>& args) override;
  Outcome<std::map<int, std::string>> states(const std::string& job_id) override;
  Outcome<bool> cancel(const std::string& job_id, int task) override;

 private:
  ChildResult command(const std::string& name, const std::vector<std::string>& args);
  Launcher& launcher_;
  std::string bin_dir_;
  double timeout_s_;
};

/// "123" or "123;cluster" (sbatch --parsable) -> "123"; empty when not a job id.
std::string parse_sbatch_output(const std::string& out);
/// squeue -h -r -o "%i %T" lines ("123_4 RUNNING") of job 123 -> {4: RUNNING}.
std::map<int, std::string> parse_squeue_output(const std::string& out, const std::string& job_id);
/// scontrol -o show job lines -> task index -> JobState.
std::map<int, std::string> parse_scontrol_output(const std::string& out, const std::string& job_id);
/// 0-(n-1)%k, or 0-(n-1) when k <= 0.
std::string array_spec(int n, int k);

struct SlurmConfig {
  std::string shared_dir;         // chunks go to shared_dir/chunks/<chunk>/ (seen by every node)
  std::string results_dir;        // DIR/results: where ingested HDF5 files go
  std::string engine;             // the ccmpd executable the tasks run (same path on the nodes)
  int chunk_size = 64;            // jobs per array
  int max_parallel = 8;           // K of --array=0-N%K (0: no limit)
  double poll_s = 2.0;            // squeue / marker poll period
  double lease_s = 60.0;          // the lease the server keeps alive for each task
  double grace_s = 30.0;          // a task Slurm ended without a marker fails after this long
  int threads_per_job = 1;        // --cpus-per-task and OMP_NUM_THREADS
  double time_limit_s = 3600.0;   // --time of each task
  double memory_mb = 0.0;         // --mem of each task (0: Slurm's default)
  std::string partition;          // --partition (empty: default)
  std::vector<std::string> extra_args;  // more sbatch arguments
  std::string srun = "srun";      // starts the ranks of a task with resources.ranks > 1
  std::string mpi_type = "pmix";  // srun --mpi=... (OpenMPI 4 wires up through PMIx)
};

/// `ccmpd serve --executor slurm` options.
struct SlurmOptions {
  std::string shared_dir;          // default DIR/slurm
  int chunk_size = 64;
  int max_parallel = 8;
  double poll_s = 2.0;
  double grace_s = 30.0;
  std::string partition;
  std::string bin_dir;
  std::string mpi_type = "pmix";
  std::vector<std::string> extra_args;
  void add(CLI::App* cmd);
};

class SlurmExecutor {
 public:
  SlurmExecutor(std::string db_path, SlurmClient& slurm, const Clock& clock, SlurmConfig config, std::string owner);
  ~SlurmExecutor();

  /// Cancels arrays left by an earlier server process (chunks without an `ingested` file).
  int recover();
  void start();
  /// Cancels the running arrays and gives their jobs back to the queue.
  void stop();
  void notify();

  /// One dispatch step: claims up to chunk_size queued jobs, writes their manifest and submits the
  /// array. Returns the number of jobs submitted (tests call it directly).
  int dispatch_once(Store& store);
  /// One follow step: heartbeats, ingests done markers, cancels lost tasks, fails vanished ones.
  /// Returns the number of tasks that ended in this step.
  int follow_once(Store& store);
  /// Chunks (arrays) still followed.
  std::size_t active_chunks() const;

 private:
  struct Task {
    Claim claim;
    int index = 0;
    bool ended = false;
    double gone_since = 0.0;  // when Slurm was first seen to have ended it without a marker
    std::string last_state;
  };
  struct Chunk {
    std::string name, dir, job_id;
    std::vector<Task> tasks;
  };
  void loop();
  bool ingest(Store& store, Chunk& chunk, Task& task);
  void finish_chunk(Chunk& chunk);

  std::string db_path_;
  SlurmClient& slurm_;
  const Clock& clock_;
  SlurmConfig config_;
  std::string owner_;
  int seq_ = 0;
  std::vector<Chunk> chunks_;
  mutable std::mutex chunks_mutex_;
  std::atomic<bool> stopping_{false};
  std::mutex mutex_;
  std::condition_variable wake_;
  std::thread thread_;
};

/// `ccmpd slurm-task MANIFEST [--index I]`: runs task I (default $SLURM_ARRAY_TASK_ID) of a chunk
/// with the given launcher; writes the HDF5 file and the done marker. Returns the exit code.
int run_slurm_task(const std::string& manifest_path, int index, const std::string& engine, Launcher& launcher);

}  // namespace ccmpd::server
