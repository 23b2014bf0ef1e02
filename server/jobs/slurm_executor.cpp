#include "jobs/slurm_executor.hpp"

#include <CLI/CLI.hpp>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <utility>

#include "core/atomic_file.hpp"
#include "store/h5_result.hpp"
#include "studies/report.hpp"
#include "spec/spec.hpp"
#include "store/text_file.hpp"
#include "jobs/worker.hpp"

namespace ccmpd::server {

namespace fs = std::filesystem;

namespace {


class QuietWatcher final : public ChildWatcher {
 public:
  void on_stderr_line(const std::string&) override {}
  bool keep_going() override { return true; }
};

bool terminal_state(const std::string& s) {
  return s != "PENDING" && s != "RUNNING" && s != "CONFIGURING" && s != "COMPLETING" && s != "REQUEUED" &&
         s != "RESIZING" && s != "SUSPENDED" && s != "STAGE_OUT" && s != "SIGNALING" && s != "RESV_DEL_HOLD" &&
         s != "REQUEUE_FED" && s != "REQUEUE_HOLD";
}

std::string task_dir(int index) { return "task-" + std::to_string(index); }

std::string sanitize(const std::string& s) {
  std::string out;
  for (char c : s) out += std::isalnum(static_cast<unsigned char>(c)) ? c : '-';
  return out;
}

}  // namespace

// ---------------------------------------------------------------- parsing helpers

std::string parse_sbatch_output(const std::string& out) {
  std::string first = out.substr(0, out.find('\n'));
  first = first.substr(0, first.find(';'));
  while (!first.empty() && std::isspace(static_cast<unsigned char>(first.back()))) first.pop_back();
  if (first.empty()) return {};
  for (char c : first)
    if (!std::isdigit(static_cast<unsigned char>(c))) return {};
  return first;
}

std::map<int, std::string> parse_squeue_output(const std::string& out, const std::string& job_id) {
  std::map<int, std::string> states;
  std::istringstream in(out);
  std::string id, state;
  while (in >> id >> state) {
    const std::string prefix = job_id + "_";
    if (id.rfind(prefix, 0) != 0) continue;
    const std::string rest = id.substr(prefix.size());
    if (rest.empty() || rest.find_first_not_of("0123456789") != std::string::npos) continue;  // "[2-5%2]" ranges
    states[std::stoi(rest)] = state;
  }
  return states;
}

std::map<int, std::string> parse_scontrol_output(const std::string& out, const std::string& job_id) {
  std::map<int, std::string> states;
  std::istringstream in(out);
  std::string line;
  while (std::getline(in, line)) {
    auto field = [&](const std::string& key) {
      const auto p = line.find(key + "=");
      if (p == std::string::npos) return std::string();
      const auto b = p + key.size() + 1;
      return line.substr(b, line.find(' ', b) - b);
    };
    if (field("ArrayJobId") != job_id) continue;
    const std::string task = field("ArrayTaskId");
    if (task.empty() || task.find_first_not_of("0123456789") != std::string::npos) continue;
    states[std::stoi(task)] = field("JobState");
  }
  return states;
}

std::string array_spec(int n, int k) {
  std::string s = "0-" + std::to_string(std::max(0, n - 1));
  if (k > 0) s += "%" + std::to_string(k);
  return s;
}

// ---------------------------------------------------------------- the real commands

ChildResult CommandSlurmClient::command(const std::string& name, const std::vector<std::string>& args) {
  LaunchSpec spec;
  spec.argv.push_back(bin_dir_.empty() ? find_executable(name) : bin_dir_ + "/" + name);
  spec.argv.insert(spec.argv.end(), args.begin(), args.end());
  spec.limits.wall_s = timeout_s_;
  spec.max_stdout_bytes = 16u << 20;
  QuietWatcher watcher;
  return launcher_.run(spec, watcher);
}

Outcome<std::string> CommandSlurmClient::submit(const std::string& script, const std::string& array,
                                                const std::vector<std::string>& args) {
  std::vector<std::string> a = {"--parsable", "--array=" + array};
  a.insert(a.end(), args.begin(), args.end());
  a.push_back(script);
  const ChildResult r = command("sbatch", a);
  const std::string id = parse_sbatch_output(r.out);
  if (!r.started || r.exit_code != 0 || id.empty())
    return Error{"", "sbatch failed (exit " + std::to_string(r.exit_code) + "): " + r.start_error + r.err_tail + r.out, ErrorKind::io};
  return id;
}

Outcome<std::map<int, std::string>> CommandSlurmClient::states(const std::string& job_id) {
  const ChildResult q = command("squeue", {"-h", "-r", "-t", "all", "-j", job_id, "-o", "%i %T"});
  if (q.started && q.exit_code == 0) {
    auto s = parse_squeue_output(q.out, job_id);
    if (!s.empty()) return s;
  }
  // squeue has nothing (or refused the id once the job left its list): ask scontrol.
  const ChildResult c = command("scontrol", {"-o", "show", "job", job_id});
  if (c.started && c.exit_code == 0) return parse_scontrol_output(c.out, job_id);
  if (c.started && (c.err_tail.find("Invalid job id") != std::string::npos || q.err_tail.find("Invalid job id") != std::string::npos))
    return std::map<int, std::string>{};
  return Error{"", "squeue/scontrol failed: " + q.start_error + q.err_tail + c.err_tail, ErrorKind::io};
}

Outcome<bool> CommandSlurmClient::cancel(const std::string& job_id, int task) {
  const ChildResult r = command("scancel", {task >= 0 ? job_id + "_" + std::to_string(task) : job_id});
  if (!r.started || r.exit_code != 0) return Error{"", "scancel failed: " + r.start_error + r.err_tail, ErrorKind::io};
  return true;
}

// ---------------------------------------------------------------- options

void SlurmOptions::add(CLI::App* cmd) {
  cmd->add_option("--slurm-shared-dir", shared_dir, "directory every node sees, for manifests, results and done markers (default DIR/slurm)");
  cmd->add_option("--slurm-chunk", chunk_size, "jobs per job array")->capture_default_str()->check(CLI::Range(1, 10000));
  cmd->add_option("--slurm-parallel", max_parallel, "K of --array=0-N%K: tasks of one array running at once (0: no limit)")
      ->capture_default_str()->check(CLI::Range(0, 100000));
  cmd->add_option("--slurm-poll", poll_s, "seconds between squeue polls")->capture_default_str()->check(CLI::Range(0.05, 3600.0));
  cmd->add_option("--slurm-grace", grace_s, "seconds a task Slurm ended without a done marker may take to show one")
      ->capture_default_str()->check(CLI::Range(0.0, 3600.0));
  cmd->add_option("--slurm-partition", partition, "sbatch --partition");
  cmd->add_option("--slurm-bin", bin_dir, "directory of sbatch/squeue/scontrol/scancel (default: PATH)");
  cmd->add_option("--slurm-mpi", mpi_type, "srun --mpi=TYPE for jobs with resources.ranks > 1 (pmix, pmi2, ...)")->capture_default_str();
  cmd->add_option("--sbatch-arg", extra_args, "extra sbatch argument (repeatable), e.g. --sbatch-arg=--account=mech");
}

// ---------------------------------------------------------------- executor

SlurmExecutor::SlurmExecutor(std::string db_path, SlurmClient& slurm, const Clock& clock, SlurmConfig config, std::string owner)
    : db_path_(std::move(db_path)), slurm_(slurm), clock_(clock), config_(std::move(config)), owner_(std::move(owner)) {}

SlurmExecutor::~SlurmExecutor() { stop(); }

std::size_t SlurmExecutor::active_chunks() const {
  std::lock_guard lock(chunks_mutex_);
  return chunks_.size();
}

int SlurmExecutor::recover() {
  std::error_code ec;
  int n = 0;
  for (const auto& entry : fs::directory_iterator(config_.shared_dir + "/chunks", ec)) {
    const std::string dir = entry.path().string();
    const std::string id = parse_sbatch_output(read_text(dir + "/slurm_job_id"));
    if (!id.empty() && !fs::exists(dir + "/ingested")) {
      (void)slurm_.cancel(id, -1);  // its jobs were requeued by the store's recovery
      ++n;
    }
    fs::remove_all(entry.path(), ec);
  }
  return n;
}

int SlurmExecutor::dispatch_once(Store& store) {
  std::vector<Claim> claims;
  while (static_cast<int>(claims.size()) < config_.chunk_size) {
    auto c = store.claim(owner_, config_.lease_s);
    if (!c) break;
    claims.push_back(std::move(*c));
  }
  if (claims.empty()) return 0;
  Chunk chunk;
  chunk.name = sanitize(owner_) + "-c" + std::to_string(++seq_);
  chunk.dir = config_.shared_dir + "/chunks/" + chunk.name;
  std::error_code ec;
  fs::create_directories(chunk.dir, ec);
  json tasks = json::array();
  std::string problem;
  int max_ranks = 1;  // every task of the array gets the allocation of the chunk's largest
  for (std::size_t i = 0; i < claims.size(); ++i) {
    Task t;
    t.claim = claims[i];
    t.index = static_cast<int>(i);
    const std::string td = chunk.dir + "/" + task_dir(t.index);
    fs::create_directories(td, ec);
    if (auto w = write_file_atomic(td + "/spec.json", claims[i].spec.dump(2) + "\n"); !w) problem = w.errors().front().reason;
    const int ranks = requested_ranks(claims[i].spec);
    max_ranks = std::max(max_ranks, ranks);
    tasks.push_back({{"index", t.index}, {"job_id", claims[i].job_id}, {"attempt", claims[i].attempt},
                     {"spec_sha256", claims[i].spec_hash}, {"dir", task_dir(t.index)}, {"ranks", ranks}});
    chunk.tasks.push_back(std::move(t));
  }
  const json manifest = {{"format", "ccmpd-slurm-manifest/1"}, {"chunk", chunk.name}, {"engine", config_.engine},
                         {"threads_per_job", config_.threads_per_job}, {"time_limit_s", config_.time_limit_s},
                         {"srun", config_.srun}, {"mpi_type", config_.mpi_type}, {"tasks", tasks}};
  const std::string manifest_path = chunk.dir + "/manifest.json";
  const std::string script = chunk.dir + "/chunk.sbatch";
  std::ostringstream sh;
  sh << "#!/bin/sh\n# ccmpd chunk " << chunk.name << ": task $SLURM_ARRAY_TASK_ID of manifest.json\n"
     << "export OMP_NUM_THREADS=" << std::max(1, config_.threads_per_job) << "\n"
     << "exec '" << config_.engine << "' slurm-task '" << manifest_path << "'\n";
  for (const auto& [path, text] : {std::pair{manifest_path, manifest.dump(2) + "\n"}, std::pair{script, sh.str()}}) {
    if (!problem.empty()) break;
    if (auto w = write_file_atomic(path, text); !w) problem = w.errors().front().reason;
  }
  std::vector<std::string> args = {"--job-name=ccmpd-" + chunk.name, "--output=" + chunk.dir + "/slurm-%A_%a.out",
                                   "--chdir=" + chunk.dir, "--cpus-per-task=" + std::to_string(std::max(1, config_.threads_per_job))};
  if (max_ranks > 1) args.push_back("--ntasks=" + std::to_string(max_ranks));
  if (config_.time_limit_s > 0)
    args.push_back("--time=" + std::to_string(std::max(1, static_cast<int>(std::ceil(config_.time_limit_s / 60.0)))));
  if (config_.memory_mb > 0) args.push_back("--mem=" + std::to_string(static_cast<long>(config_.memory_mb)));
  if (!config_.partition.empty()) args.push_back("--partition=" + config_.partition);
  args.insert(args.end(), config_.extra_args.begin(), config_.extra_args.end());
  Outcome<std::string> id = problem.empty() ? slurm_.submit(script, array_spec(static_cast<int>(claims.size()), config_.max_parallel), args)
                                            : Outcome<std::string>(Error{"", problem, ErrorKind::io});
  if (!id) {
    // The scheduler refused the chunk: the jobs fail with its reason (no Slurm job exists to follow).
    for (const auto& c : claims) store.fail(c, "slurm: " + format_errors(id.errors()), {});
    fs::remove_all(chunk.dir, ec);
    return 0;
  }
  chunk.job_id = *id;
  write_file_atomic(chunk.dir + "/slurm_job_id", chunk.job_id + "\n");
  std::fprintf(stderr, "ccmpd: slurm: chunk %s: %zu job(s) as array %s (--array=%s)\n", chunk.name.c_str(), claims.size(),
               chunk.job_id.c_str(), array_spec(static_cast<int>(claims.size()), config_.max_parallel).c_str());
  std::lock_guard lock(chunks_mutex_);
  chunks_.push_back(std::move(chunk));
  return static_cast<int>(claims.size());
}

bool SlurmExecutor::ingest(Store& store, Chunk& chunk, Task& task) {
  const std::string td = chunk.dir + "/" + task_dir(task.index);
  const json done = json::parse(read_text(td + "/done.json"), nullptr, false);
  if (done.is_discarded() || !done.is_object()) return false;  // not there (yet)
  task.ended = true;
  RunStats stats;
  const json st = done.value("stats", json::object());
  stats.wall_s = st.value("wall_s", 0.0);
  stats.cpu_s = st.value("cpu_s", 0.0);
  stats.max_rss_kb = st.value("max_rss_kb", 0L);
  stats.exit_code = st.value("exit_code", -1);
  stats.signal = st.value("signal", 0);
  if (done.value("job_id", std::int64_t{0}) != task.claim.job_id || done.value("attempt", 0) != task.claim.attempt) {
    store.fail(task.claim, "slurm: the done marker of " + td + " names another job", stats);
    return true;
  }
  if (!done.value("ok", false)) {
    store.fail(task.claim, done.value("error", std::string("the slurm task failed")), stats);
    return true;
  }
  // The task adopted the engine's file under its stored name (run_engine_attempt); it and its
  // XDMF sidecar move into the results directory as they are.
  const std::string from = td + "/" + done.value("h5", std::string());
  const std::string to = config_.results_dir + "/" + result_file_name(task.claim.job_id, task.claim.attempt);
  std::error_code mkdir_ec;
  fs::create_directories(config_.results_dir, mkdir_ec);
  if (auto moved = move_result_file(from, to); !moved) {
    store.fail(task.claim, "slurm: cannot move " + from + " to " + to + ": " + format_errors(moved.errors()), stats);
    return true;
  }
  ResultRecord record;
  record.result = done.value("result", json::object());
  record.summary = summarise_result(record.result);
  record.h5_path = to;
  record.stats = stats;
  record.history = record.result.contains("history") && record.result["history"].is_array() ? record.result["history"] : json::array();
  if (!store.complete(task.claim, record)) {
    std::error_code ec;
    fs::remove(to, ec);  // cancelled or requeued meanwhile: not this job's result
    fs::remove(xdmf_path_of(to), ec);
  }
  return true;
}

int SlurmExecutor::follow_once(Store& store) {
  std::vector<Chunk> chunks;
  {
    std::lock_guard lock(chunks_mutex_);
    chunks.swap(chunks_);
  }
  int ended = 0;
  std::vector<Chunk> keep;
  for (auto& chunk : chunks) {
    auto states = slurm_.states(chunk.job_id);
    for (auto& task : chunk.tasks) {
      if (task.ended) continue;
      if (ingest(store, chunk, task)) {
        ++ended;
        continue;
      }
      // Slurm's view first (squeue failing once leaves the last known state), then the lease:
      // still the job's attempt? If not (cancelled, or requeued elsewhere), scancel the task.
      std::string state = task.last_state;
      if (states) {
        const auto it = states->find(task.index);
        state = it == states->end() ? std::string("GONE") : it->second;
        task.last_state = state;
      }
      bool holds = true;
      try {
        holds = store.heartbeat(task.claim, config_.lease_s, state == "RUNNING" ? 0.5 : 0.0,
                                "slurm " + chunk.job_id + "_" + std::to_string(task.index) + " " +
                                    (state.empty() ? std::string("SUBMITTED") : state));
      } catch (const std::exception&) {
        // The store is briefly unavailable: the lease has slack.
      }
      if (!holds) {
        (void)slurm_.cancel(chunk.job_id, task.index);
        task.ended = true;
        ++ended;
        continue;
      }
      if (!states) continue;  // squeue failed this time: judge nothing, ask again next poll
      if (!terminal_state(state)) {
        task.gone_since = 0.0;
        continue;
      }
      // Slurm says it ended, but no marker: give the shared filesystem the grace period.
      const double now = clock_.now();
      if (task.gone_since == 0.0) task.gone_since = now;
      if (now - task.gone_since >= config_.grace_s) {
        const std::string log = read_text(chunk.dir + "/slurm-" + chunk.job_id + "_" + std::to_string(task.index) + ".out");
        store.fail(task.claim,
                   "slurm task " + chunk.job_id + "_" + std::to_string(task.index) + " ended (" + state +
                       ") without a done marker" + (log.empty() ? "" : ": " + log.substr(log.size() > 600 ? log.size() - 600 : 0)),
                   {});
        task.ended = true;
        ++ended;
      }
    }
    bool all = true;
    for (const auto& t : chunk.tasks) all = all && t.ended;
    if (all) finish_chunk(chunk);
    else keep.push_back(std::move(chunk));
  }
  std::lock_guard lock(chunks_mutex_);
  for (auto& c : keep) chunks_.push_back(std::move(c));
  return ended;
}

void SlurmExecutor::finish_chunk(Chunk& chunk) {
  std::error_code ec;
  write_file_atomic(chunk.dir + "/ingested", "done\n");
  fs::remove_all(chunk.dir, ec);
}

void SlurmExecutor::start() {
  stopping_ = false;
  std::error_code ec;
  fs::create_directories(config_.shared_dir + "/chunks", ec);
  std::fprintf(stderr, "ccmpd: slurm executor: job arrays of up to %d job(s), %%%d at once, shared directory %s, poll %.3g s\n",
               config_.chunk_size, config_.max_parallel, config_.shared_dir.c_str(), config_.poll_s);
  thread_ = std::thread([this] { loop(); });
}

void SlurmExecutor::notify() { wake_.notify_all(); }

void SlurmExecutor::loop() {
  auto opened = Store::open(db_path_, clock_);
  if (!opened) {
    std::fprintf(stderr, "ccmpd: slurm executor: %s\n", format_errors(opened.errors()).c_str());
    return;
  }
  Store& store = **opened;
  while (!stopping_.load()) {
    try {
      store.requeue_expired();
      follow_once(store);
      dispatch_once(store);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "ccmpd: slurm executor: %s\n", e.what());
    }
    std::unique_lock lock(mutex_);
    wake_.wait_for(lock, std::chrono::duration<double>(config_.poll_s), [this] { return stopping_.load(); });
  }
  // Graceful stop: cancel what runs and give the jobs back to the queue, as local workers do.
  std::lock_guard lock(chunks_mutex_);
  for (auto& chunk : chunks_) {
    (void)slurm_.cancel(chunk.job_id, -1);
    for (auto& t : chunk.tasks)
      if (!t.ended) store.release(t.claim, "server shutting down");
    std::error_code ec;
    fs::remove_all(chunk.dir, ec);
  }
  chunks_.clear();
}

void SlurmExecutor::stop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

// ---------------------------------------------------------------- the task side

int run_slurm_task(const std::string& manifest_path, int index, const std::string& engine, Launcher& launcher) {
  const json manifest = json::parse(read_text(manifest_path), nullptr, false);
  if (manifest.is_discarded() || !manifest.contains("tasks")) {
    std::fprintf(stderr, "ccmpd: slurm-task: cannot read the manifest %s\n", manifest_path.c_str());
    return 2;
  }
  if (index < 0 || index >= static_cast<int>(manifest["tasks"].size())) {
    std::fprintf(stderr, "ccmpd: slurm-task: no task %d in %s\n", index, manifest_path.c_str());
    return 2;
  }
  const json& task = manifest["tasks"][static_cast<std::size_t>(index)];
  const std::string dir = fs::path(manifest_path).parent_path().string() + "/" + task.value("dir", task_dir(index));
  const std::int64_t job_id = task.value("job_id", std::int64_t{0});
  const int attempt = task.value("attempt", 0);
  const double wall = manifest.value("time_limit_s", 0.0);
  EngineAttempt run;
  run.job_id = job_id;
  run.attempt = attempt;
  run.out_dir = dir + "/out";
  const std::string exe = engine.empty() ? manifest.value("engine", self_executable()) : engine;
  run.launch.argv = {exe, "run", dir + "/spec.json", "--out", run.out_dir};
  if (const int ranks = task.value("ranks", 1); ranks > 1)
    // The ranks of one engine run as a job step of this task's allocation (--ntasks of the chunk).
    run.launch.argv.insert(run.launch.argv.begin(), {find_executable(manifest.value("srun", std::string("srun"))), "--ntasks=" + std::to_string(ranks),
                                                     "--mpi=" + manifest.value("mpi_type", std::string("pmix"))});
  run.launch.env = job_environment(manifest.value("threads_per_job", 1), std::getenv("GLIBC_TUNABLES"));
  run.launch.limits.wall_s = wall;
  QuietWatcher watcher;
  // The same attempt path as the local workers: the engine's result.h5 gets the attempt's
  // attributes and is moved, under its stored name, into the task directory; the server moves it on.
  Hdf5ResultWriter writer(dir);
  const AttemptResult r = run_engine_attempt(launcher, watcher, writer, run);
  const ChildResult& child = r.child;
  json done = {{"format", "ccmpd-slurm-done/1"}, {"job_id", job_id}, {"attempt", attempt}, {"index", index},
               {"stats", {{"wall_s", child.wall_s}, {"cpu_s", child.cpu_s}, {"max_rss_kb", child.max_rss_kb},
                          {"exit_code", child.exit_code}, {"signal", child.signal}}}};
  const char* host = std::getenv("SLURMD_NODENAME");
  if (host) done["node"] = host;
  if (r.kind == AttemptResult::Kind::stored) {
    done["ok"] = true;
    done["h5"] = fs::path(r.path).filename().string();
    done["result"] = r.result;
  } else {
    done["ok"] = false;
    done["error"] = r.kind == AttemptResult::Kind::stopped ? std::string("the engine was stopped") : r.error;
  }
  std::error_code ec;
  fs::remove_all(dir + "/out", ec);
  if (auto w = write_file_atomic(dir + "/done.json", done.dump() + "\n"); !w) {
    std::fprintf(stderr, "ccmpd: slurm-task: %s\n", w.errors().front().reason.c_str());
    return 1;
  }
  return done.value("ok", false) ? 0 : 1;
}

}  // namespace ccmpd::server
