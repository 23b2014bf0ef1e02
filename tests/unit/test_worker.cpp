// JobExecutor with a fake launcher and a fake result writer: what reaches the store on success,
// failure, cancel and lost lease.
#include <gtest/gtest.h>

#include <cstdlib>

#include <csignal>
#include <filesystem>
#include <fstream>
#include <functional>

#include "store/clock.hpp"
#include "service/test_support.hpp"
#include "store/store.hpp"
#include "jobs/worker.hpp"

using namespace ccmpd::server;
using ccmpd::test::TempDir;
using nlohmann::json;

namespace {

class FakeLauncher final : public Launcher {
 public:
  std::function<ChildResult(const LaunchSpec&, ChildWatcher&)> behaviour;
  std::vector<LaunchSpec> launched;
  ChildResult run(const LaunchSpec& spec, ChildWatcher& watcher) override {
    launched.push_back(spec);
    return behaviour(spec, watcher);
  }
};

class FakeWriter final : public ResultWriter {
 public:
  std::vector<AdoptRequest> adopted;
  std::vector<std::string> discarded;
  std::function<void()> on_write;
  std::vector<std::string> failures;  // the next adoptions fail with these reasons, in turn
  ccmpd::Outcome<std::string> adopt(const AdoptRequest& r) override {
    if (!failures.empty()) {
      const std::string why = failures.front();
      failures.erase(failures.begin());
      return ccmpd::Error{"", why, ccmpd::ErrorKind::io};
    }
    adopted.push_back(r);
    if (on_write) on_write();
    return std::string("/results/j" + std::to_string(r.job_id) + ".h5");
  }
  void discard(const std::string& path) override { discarded.push_back(path); }
};

const char* kResult = R"({"scene": "bar1d", "nodes": 3, "pd_nodes": 1, "horizon": 3.0, "m": 3.0, "dx": 1.0,
  "sum_F": [-2.0e-7], "sum_abs_F": [4.0e-4], "e_r": [5.0e-4], "F_analytical": [-2.6e-7],
  "spec_sha256": "abc", "code_version": "test", "history": [{"step": 0, "e_r": {"a": 0.1}}]})";

struct WorkerTest : ::testing::Test {
  TempDir dir;
  FakeClock clock;
  std::unique_ptr<Store> store;
  FakeLauncher launcher;
  FakeWriter writer;
  WorkerConfig config;
  std::atomic<bool> stopping{false};
  std::int64_t job_id = 0;

  void SetUp() override {
    store = std::move(*Store::open(dir / "db.sqlite", clock));
    config.work_dir = dir / "work";
    config.engine = "/path/to/ccmpd";
    config.heartbeat_s = 0.0;
    config.limits.wall_s = 5;
    job_id = store->submit_job(NewJob{"h", {{"scene", "bar1d"}}, "bar1d"}, false).id;
  }
  ExecOutcome run_one() {
    auto claim = store->claim("w", 30);
    EXPECT_TRUE(claim.has_value());
    JobExecutor exec(*store, launcher, writer, clock, config);
    return exec.execute(*claim, stopping);
  }
};

ChildResult exited(int code, std::string out, std::string err = "") {
  ChildResult r;
  r.started = true;
  r.exit_code = code;
  r.out = std::move(out);
  r.err_tail = std::move(err);
  r.wall_s = 0.4;
  r.cpu_s = 0.3;
  r.max_rss_kb = 5000;
  return r;
}

}  // namespace

TEST(WorkerParsing, SummaryKeepsTheReportKeys) {
  const json s = summarise_result(json::parse(kResult));
  EXPECT_EQ(s["e_r"][0], 5.0e-4);
  EXPECT_EQ(s["F_analytical"][0], -2.6e-7);
  EXPECT_FALSE(s.contains("history"));
  // A run without a per-typing e_r history (bar1d, plate2d) gets no e_r_schemes.
  json plain = json::parse(kResult);
  plain.erase("history");
  EXPECT_FALSE(summarise_result(plain).contains("e_r_schemes"));
}

TEST(WorkerParsing, CrackRunsSummariseTheSchemeErOfTheHistory) {
  // three_point_bending / brokenshire: e_r per typing per step (89)/(91); the per-component e_r of
  // the final reactions has a degenerate x component (one pinned x dof: e_r_x = 1).
  const json r = json::parse(R"({"scene": "three_point_bending", "e_r": [1.0, 2.5e-3],
    "history": [{"step": 0, "e_r": {"scheme1": 0.0, "scheme2": 0.0}},
                {"step": 1, "e_r": {"scheme1": 4.0e-2, "scheme2": 1.0e-3}},
                {"step": 2, "e_r": {"scheme1": 3.0e-2, "scheme2": 2.0e-3}},
                {"step": 3, "e_r": {"scheme1": 1.5e-2, "scheme2": null}}]})");
  const json s = summarise_result(r);
  EXPECT_EQ(s["e_r"], json::parse("[1.0, 2.5e-3]"));  // the old key keeps its meaning
  ASSERT_TRUE(s.contains("e_r_schemes")) << s.dump();
  const json& e = s["e_r_schemes"];
  EXPECT_EQ(e["scheme1"]["last"], 1.5e-2);
  EXPECT_EQ(e["scheme1"]["last_step"], 3);
  EXPECT_EQ(e["scheme1"]["max"], 4.0e-2);
  EXPECT_EQ(e["scheme1"]["max_step"], 1);
  EXPECT_EQ(e["scheme2"]["last"], 2.0e-3);  // step 3 has no number for scheme 2
  EXPECT_EQ(e["scheme2"]["last_step"], 2);
  EXPECT_EQ(e["scheme2"]["max"], 2.0e-3);
  EXPECT_EQ(e["scheme2"]["max_step"], 2);
  EXPECT_TRUE(scheme_e_r(json::array()).is_null());
}

TEST_F(WorkerTest, SuccessStoresSummaryFileAndHistory) {
  launcher.behaviour = [](const LaunchSpec& spec, ChildWatcher& w) {
    // The engine is asked to run the spec into an output directory.
    EXPECT_EQ(spec.argv[1], "run");
    EXPECT_TRUE(std::filesystem::exists(spec.argv[2]));
    EXPECT_EQ(spec.argv[3], "--out");
    w.on_stderr_line("[ 30%] reactions");
    EXPECT_TRUE(w.keep_going());
    return exited(0, kResult);
  };
  EXPECT_EQ(run_one(), ExecOutcome::succeeded);
  const auto job = store->job(job_id);
  EXPECT_EQ(job->status, JobStatus::succeeded);
  const auto result = store->result(job_id);
  ASSERT_TRUE(result);
  EXPECT_EQ(result->summary["e_r"][0], 5.0e-4);
  EXPECT_EQ(result->h5_path, "/results/j1.h5");
  EXPECT_EQ(result->stats.max_rss_kb, 5000);
  // The engine's own file is adopted as it is: DIR/out/result.h5 with the attempt's figures.
  ASSERT_EQ(writer.adopted.size(), 1u);
  EXPECT_EQ(writer.adopted[0].source, (dir / "work/j1.a1/out/result.h5"));
  EXPECT_EQ(writer.adopted[0].job_id, 1);
  EXPECT_EQ(writer.adopted[0].attempt, 1);
  EXPECT_DOUBLE_EQ(writer.adopted[0].stats.wall_s, 0.4);
  EXPECT_DOUBLE_EQ(writer.adopted[0].stats.cpu_s, 0.3);
  EXPECT_EQ(writer.adopted[0].stats.max_rss_kb, 5000);
  EXPECT_EQ(store->history(job_id)[0]["e_r"]["a"], 0.1);
  ASSERT_EQ(launcher.launched.size(), 1u);
  EXPECT_EQ(launcher.launched[0].argv[0], "/path/to/ccmpd");
  EXPECT_DOUBLE_EQ(launcher.launched[0].limits.wall_s, 5.0);
  EXPECT_FALSE(std::filesystem::exists(dir / "work/j1.a1"));  // scratch removed
}

TEST(JobEnvironment, ChildrenGetTheirThreadsAndHugePagesUnlessTheServerSetsItsOwnTunables) {
  using V = std::vector<std::string>;
  EXPECT_EQ(job_environment(3, nullptr), (V{"OMP_NUM_THREADS=3", "GLIBC_TUNABLES=glibc.malloc.hugetlb=1"}));
  EXPECT_EQ(job_environment(0, nullptr), (V{"OMP_NUM_THREADS=1", "GLIBC_TUNABLES=glibc.malloc.hugetlb=1"}));
  // The server's own GLIBC_TUNABLES reaches the child through the inherited environment.
  EXPECT_EQ(job_environment(2, "glibc.malloc.arena_max=2"), (V{"OMP_NUM_THREADS=2"}));
  EXPECT_EQ(job_environment(2, ""), (V{"OMP_NUM_THREADS=2"}));  // set and empty: THP off
}

TEST_F(WorkerTest, TheChildIsStartedWithTheJobEnvironment) {
  config.threads_per_job = 2;
  launcher.behaviour = [](const LaunchSpec&, ChildWatcher&) { return exited(0, kResult); };
  const char* server = std::getenv("GLIBC_TUNABLES");
  const std::string saved = server ? server : "";
  ::unsetenv("GLIBC_TUNABLES");
  EXPECT_EQ(run_one(), ExecOutcome::succeeded);
  if (server) ::setenv("GLIBC_TUNABLES", saved.c_str(), 1);
  ASSERT_EQ(launcher.launched.size(), 1u);
  EXPECT_EQ(launcher.launched[0].env, job_environment(2, nullptr));
}

TEST_F(WorkerTest, ProgressReachesTheStoreWhileRunning) {
  launcher.behaviour = [this](const LaunchSpec&, ChildWatcher& w) {
    w.on_stderr_line("[ 80%] interface tractions");
    w.keep_going();
    const auto job = store->job(job_id);
    EXPECT_DOUBLE_EQ(job->progress, 0.8);
    EXPECT_EQ(job->stage, "interface tractions");
    return exited(0, kResult);
  };
  EXPECT_EQ(run_one(), ExecOutcome::succeeded);
}

TEST_F(WorkerTest, InvalidSpecExitFailsWithTheMessage) {
  launcher.behaviour = [](const LaunchSpec&, ChildWatcher&) {
    return exited(2, "", "ccmpd: invalid spec x: /grid/dx: must be > 0\n");
  };
  EXPECT_EQ(run_one(), ExecOutcome::failed);
  const auto job = store->job(job_id);
  EXPECT_EQ(job->status, JobStatus::failed);
  EXPECT_NE(job->error.find("invalid spec"), std::string::npos);
  EXPECT_NE(job->error.find("/grid/dx"), std::string::npos);
  EXPECT_TRUE(writer.adopted.empty());
  EXPECT_EQ(store->result_count(), 0);
}

TEST_F(WorkerTest, NumericalFailureIsARunFailureNotAnInvalidSpec) {
  // `ccmpd run` exits with exit_code(numerical) when the numerics fail (singular matrix, NaN).
  launcher.behaviour = [](const LaunchSpec&, ChildWatcher&) {
    return exited(ccmpd::exit_code(ccmpd::ErrorKind::numerical), "",
                  "[ 40%] solve\nccmpd: run failed: (spec): the stiffness matrix is singular\n");
  };
  EXPECT_EQ(run_one(), ExecOutcome::failed);
  const auto job = store->job(job_id);
  EXPECT_EQ(job->status, JobStatus::failed);
  EXPECT_EQ(job->error.rfind("run failed (exit 1)", 0), 0u) << job->error;
  EXPECT_NE(job->error.find("singular"), std::string::npos) << job->error;
  EXPECT_EQ(job->error.find("invalid spec"), std::string::npos) << job->error;
  EXPECT_EQ(job->error.find("[ 40%]"), std::string::npos) << job->error;  // progress lines are left out
  EXPECT_EQ(store->result_count(), 0);
}

TEST(WorkerFailure, TheExitStatusOfEachErrorKindReadsBackAsThatKind) {
  using ccmpd::ErrorKind;
  EXPECT_EQ(ccmpd::exit_code(ErrorKind::invalid_spec), 2);
  EXPECT_EQ(ccmpd::exit_code(ErrorKind::resource), 3);
  EXPECT_EQ(ccmpd::http_status(ErrorKind::invalid_spec), 422);
  EXPECT_EQ(ccmpd::http_status(ErrorKind::resource), 409);
  const Limits limits;
  for (const ErrorKind kind : {ErrorKind::numerical, ErrorKind::io, ErrorKind::cancelled, ErrorKind::internal}) {
    SCOPED_TRACE(ccmpd::kind_name(kind));
    // Only a spec error is an invalid spec: the others are failed runs (exit 1, HTTP 500).
    EXPECT_EQ(ccmpd::exit_code(kind), 1);
    EXPECT_EQ(ccmpd::http_status(kind), 500);
    const std::string why = describe_failure(exited(ccmpd::exit_code(kind), "", "ccmpd: run failed: x\n"), limits);
    EXPECT_EQ(why.rfind("run failed (exit 1): ", 0), 0u) << why;
  }
  EXPECT_EQ(describe_failure(exited(ccmpd::exit_code(ErrorKind::invalid_spec), "", "ccmpd: x\n"), limits).rfind("invalid spec: ", 0), 0u);
  EXPECT_EQ(describe_failure(exited(ccmpd::exit_code(ErrorKind::resource), "", "ccmpd: x\n"), limits).rfind("refused (resources): ", 0),
            0u);
}

TEST_F(WorkerTest, CrashAndTimeoutFail) {
  launcher.behaviour = [](const LaunchSpec&, ChildWatcher&) {
    ChildResult r = exited(-1, "");
    r.signal = SIGSEGV;
    return r;
  };
  EXPECT_EQ(run_one(), ExecOutcome::failed);
  EXPECT_NE(store->job(job_id)->error.find("signal 11"), std::string::npos);
  const auto second = store->submit_job(NewJob{"h2", {{"scene", "bar1d"}}, "bar1d"}, false).id;
  launcher.behaviour = [](const LaunchSpec&, ChildWatcher&) {
    ChildResult r = exited(-1, "");
    r.signal = SIGKILL;
    r.timed_out = true;
    return r;
  };
  EXPECT_EQ(run_one(), ExecOutcome::failed);
  EXPECT_NE(store->job(second)->error.find("wall-time limit"), std::string::npos);
}

TEST_F(WorkerTest, GarbageOutputFails) {
  launcher.behaviour = [](const LaunchSpec&, ChildWatcher&) { return exited(0, "not json"); };
  EXPECT_EQ(run_one(), ExecOutcome::failed);
  EXPECT_NE(store->job(job_id)->error.find("not a JSON"), std::string::npos);
}

TEST_F(WorkerTest, CancelWhileRunningKillsAndStoresNothing) {
  launcher.behaviour = [this](const LaunchSpec&, ChildWatcher& w) {
    EXPECT_TRUE(w.keep_going());
    store->cancel_job(job_id);  // POST /v1/jobs/{id}/cancel from another thread
    ChildResult r = exited(-1, "");
    for (int i = 0; i < 10 && w.keep_going(); ++i) {}
    r.stopped = !w.keep_going();
    r.signal = SIGKILL;
    EXPECT_TRUE(r.stopped);
    return r;
  };
  EXPECT_EQ(run_one(), ExecOutcome::lost);
  EXPECT_EQ(store->job(job_id)->status, JobStatus::cancelled);
  EXPECT_TRUE(writer.adopted.empty());
  EXPECT_EQ(store->result_count(), 0);
}

TEST_F(WorkerTest, LeaseLostBeforeCommitDiscardsTheFile) {
  launcher.behaviour = [](const LaunchSpec&, ChildWatcher&) { return exited(0, kResult); };
  writer.on_write = [this] {
    clock.advance(60);  // the lease runs out while the file is written
    store->requeue_expired();
  };
  EXPECT_EQ(run_one(), ExecOutcome::lost);
  EXPECT_EQ(store->job(job_id)->status, JobStatus::queued);
  EXPECT_EQ(store->result_count(), 0);
  ASSERT_EQ(writer.discarded.size(), 1u);
  EXPECT_EQ(writer.discarded[0], "/results/j1.h5");
}

TEST_F(WorkerTest, ShutdownReleasesTheJob) {
  launcher.behaviour = [this](const LaunchSpec&, ChildWatcher& w) {
    stopping = true;
    ChildResult r = exited(-1, "");
    r.stopped = !w.keep_going();
    r.signal = SIGKILL;
    return r;
  };
  EXPECT_EQ(run_one(), ExecOutcome::released);
  EXPECT_EQ(store->job(job_id)->status, JobStatus::queued);
  EXPECT_EQ(store->job(job_id)->attempts, 0);
}

// A child killed from outside (kill -9 by an operator, the OOM killer) is retried with backoff up
// to max_attempts; the reason says what happened and names no memory limit (no allocation failed).
TEST_F(WorkerTest, AChildKilledFromOutsideIsRetriedWithBackoff) {
  config.limits.memory_bytes = std::size_t(512) << 20;
  config.retry_backoff_s = 4.0;
  launcher.behaviour = [](const LaunchSpec&, ChildWatcher&) {
    ChildResult r = exited(-1, "");
    r.signal = SIGKILL;
    return r;
  };
  JobExecutor exec(*store, launcher, writer, clock, config);
  auto claim = store->claim("w", 30);
  ASSERT_TRUE(claim);
  EXPECT_EQ(exec.execute(*claim, stopping), ExecOutcome::retried);
  auto job = store->job(job_id);
  EXPECT_EQ(job->status, JobStatus::queued);
  EXPECT_EQ(job->error, "attempt 1 of 3: killed by signal 9 (SIGKILL)");
  EXPECT_FALSE(store->claim("w", 30)) << "claimed again before the backoff of 4 s";
  clock.advance(4.1);
  claim = store->claim("w", 30);
  ASSERT_TRUE(claim);
  EXPECT_EQ(exec.execute(*claim, stopping), ExecOutcome::retried);
  clock.advance(4.1);
  EXPECT_FALSE(store->claim("w", 30)) << "the second backoff is twice the first";
  clock.advance(4.0);
  claim = store->claim("w", 30);
  ASSERT_TRUE(claim);
  EXPECT_EQ(claim->attempt, 3);
  EXPECT_EQ(exec.execute(*claim, stopping), ExecOutcome::failed);
  job = store->job(job_id);
  EXPECT_EQ(job->status, JobStatus::failed);
  EXPECT_EQ(job->error, "killed by signal 9 (SIGKILL) (on every one of 3 attempts)");
  EXPECT_EQ(job->error.find("memory"), std::string::npos);
  EXPECT_EQ(job->error.find("RLIMIT"), std::string::npos);
  EXPECT_EQ(launcher.launched.size(), 3u);
}

// ENOSPC while storing the result is the disk's fault, not the job's: retried, and the next
// attempt stores its result.
TEST_F(WorkerTest, NoSpaceWhileStoringTheResultIsRetried) {
  config.retry_backoff_s = 0.0;
  writer.failures = {"HDF5: cannot write /result: No space left on device (ENOSPC)"};
  launcher.behaviour = [](const LaunchSpec&, ChildWatcher&) { return exited(0, kResult); };
  EXPECT_EQ(run_one(), ExecOutcome::retried);
  auto job = store->job(job_id);
  EXPECT_EQ(job->status, JobStatus::queued);
  EXPECT_NE(job->error.find("No space left on device (ENOSPC)"), std::string::npos) << job->error;
  EXPECT_EQ(run_one(), ExecOutcome::succeeded);
  EXPECT_EQ(store->job(job_id)->status, JobStatus::succeeded);
  const auto attempts = store->attempts(job_id);
  ASSERT_EQ(attempts.size(), 2u);
  EXPECT_EQ(attempts[0]["outcome"], "retried");
  EXPECT_EQ(attempts[1]["outcome"], "succeeded");
  // Another I/O error (not the disk) is the job's: it fails at once.
  const auto other = store->submit_job(NewJob{"h3", {{"scene", "bar1d"}}, "bar1d"}, false).id;
  writer.failures = {"HDF5: cannot create /summary"};
  EXPECT_EQ(run_one(), ExecOutcome::failed);
  EXPECT_EQ(store->job(other)->status, JobStatus::failed);
}

// The engine writes its result file itself: a child that exits 1 because its disk is full is
// retried too, and one that exits 1 for another reason fails at once.
TEST_F(WorkerTest, AChildWhoseResultFileHitsAFullDiskIsRetried) {
  config.retry_backoff_s = 0.0;
  int calls = 0;
  launcher.behaviour = [&calls](const LaunchSpec&, ChildWatcher&) {
    if (++calls == 1)
      return exited(1, "", "ccmpd: cannot write results: HDF5: cannot write zeros (/d/out): No space left on device (ENOSPC)\n");
    return exited(0, kResult);
  };
  EXPECT_EQ(run_one(), ExecOutcome::retried);
  auto job = store->job(job_id);
  EXPECT_EQ(job->status, JobStatus::queued);
  EXPECT_NE(job->error.find("attempt 1 of 3"), std::string::npos) << job->error;
  EXPECT_NE(job->error.find("No space left on device"), std::string::npos) << job->error;
  EXPECT_EQ(run_one(), ExecOutcome::succeeded);
  EXPECT_EQ(calls, 2);
  const auto other = store->submit_job(NewJob{"h4", {{"scene", "bar1d"}}, "bar1d"}, false).id;
  launcher.behaviour = [](const LaunchSpec&, ChildWatcher&) {
    return exited(1, "", "ccmpd: run failed: the system is singular\n");
  };
  EXPECT_EQ(run_one(), ExecOutcome::failed);
  EXPECT_EQ(store->job(other)->status, JobStatus::failed);
}

// The RLIMIT_AS limit is named only when an allocation failed: the engine's "out of memory" exit
// or an escaped std::bad_alloc; a SIGKILL or SIGSEGV does not mention it.
TEST(WorkerFailure, TheMemoryLimitIsNamedOnlyWhenAnAllocationFailed) {
  Limits limits;
  limits.memory_bytes = std::size_t(256) << 20;
  ChildResult killed = exited(-1, "");
  killed.signal = SIGKILL;
  EXPECT_EQ(describe_failure(killed, limits), "killed by signal 9 (SIGKILL)");
  EXPECT_TRUE(transient_failure(killed));
  ChildResult segv = exited(-1, "");
  segv.signal = SIGSEGV;
  EXPECT_EQ(describe_failure(segv, limits), "killed by signal 11 (SIGSEGV)");
  EXPECT_FALSE(transient_failure(segv));
  const ChildResult oom = exited(ccmpd::exit_code(ccmpd::ErrorKind::resource), "", "ccmpd: run failed: out of memory\n");
  const std::string why = describe_failure(oom, limits);
  EXPECT_NE(why.find("RLIMIT_AS"), std::string::npos) << why;
  EXPECT_NE(why.find("256 MiB"), std::string::npos) << why;
  EXPECT_EQ(why.rfind("refused (resources)", 0), 0u) << why;
  EXPECT_FALSE(transient_failure(oom));
  ChildResult escaped = exited(-1, "", "terminate called after throwing an instance of 'std::bad_alloc'\n");
  escaped.signal = SIGABRT;
  EXPECT_NE(describe_failure(escaped, limits).find("RLIMIT_AS"), std::string::npos);
  const ChildResult refused = exited(ccmpd::exit_code(ccmpd::ErrorKind::resource), "", "ccmpd: refused: needs 9 GiB\n");
  EXPECT_EQ(describe_failure(refused, limits).find("RLIMIT"), std::string::npos);
  EXPECT_TRUE(transient_io_error("cannot store the result: x: No space left on device (ENOSPC)"));
  EXPECT_TRUE(transient_io_error("write failed: Input/output error"));
  EXPECT_FALSE(transient_io_error("HDF5: cannot create /summary"));
}

TEST(WorkerRanks, AJobAsksForItsRanksInResources) {
  EXPECT_EQ(requested_ranks(json{{"scene", "brokenshire"}}), 1);
  EXPECT_EQ(requested_ranks(json{{"resources", {{"ranks", 4}}}}), 4);
  EXPECT_EQ(requested_ranks(json{{"resources", {{"ranks", "4"}}}}), 1);  // the schema refuses it first; never trusted
}

TEST(WorkerRanks, MoreRanksThanCoresAreRefusedUnlessOversubscribing) {
  MpiLaunch mpi{"/usr/bin/mpirun", 2, false};
  EXPECT_EQ(ranks_refusal(2, mpi), "");
  EXPECT_NE(ranks_refusal(3, mpi).find("exceeds the 2 cores"), std::string::npos);
  mpi.oversubscribe = true;
  EXPECT_EQ(ranks_refusal(3, mpi), "");
  // One rank: the engine itself; more: behind mpirun, --oversubscribe only past the cores.
  EXPECT_EQ(engine_command("/bin/ccmpd", "s.json", "out", 1, mpi), (std::vector<std::string>{"/bin/ccmpd", "run", "s.json", "--out", "out"}));
  EXPECT_EQ(engine_command("/bin/ccmpd", "s.json", "out", 2, mpi),
            (std::vector<std::string>{"/usr/bin/mpirun", "-n", "2", "/bin/ccmpd", "run", "s.json", "--out", "out"}));
  EXPECT_EQ(engine_command("/bin/ccmpd", "s.json", "out", 3, mpi),
            (std::vector<std::string>{"/usr/bin/mpirun", "-n", "3", "--oversubscribe", "/bin/ccmpd", "run", "s.json", "--out", "out"}));
}

TEST_F(WorkerTest, ATwoRankJobStartsUnderMpirunAndTooManyRanksFailWithTheReason) {
  config.mpi = MpiLaunch{"/usr/bin/mpirun", 2, false};
  store->submit_job(NewJob{"h2", {{"scene", "brokenshire"}, {"resources", {{"ranks", 2}}}}, "brokenshire"}, false);
  const auto big = store->submit_job(NewJob{"h3", {{"scene", "brokenshire"}, {"resources", {{"ranks", 8}}}}, "brokenshire"}, false).id;
  launcher.behaviour = [](const LaunchSpec&, ChildWatcher&) { return exited(0, kResult); };
  EXPECT_EQ(run_one(), ExecOutcome::succeeded);  // the bar1d job of SetUp: one rank
  EXPECT_EQ(run_one(), ExecOutcome::succeeded);
  ASSERT_EQ(launcher.launched.size(), 2u);
  EXPECT_EQ(launcher.launched[0].argv[0], "/path/to/ccmpd");
  EXPECT_EQ(launcher.launched[1].argv[0], "/usr/bin/mpirun");
  EXPECT_EQ(launcher.launched[1].argv[2], "2");
  EXPECT_EQ(run_one(), ExecOutcome::failed);
  EXPECT_EQ(launcher.launched.size(), 2u);  // never started
  const auto job = store->job(big);
  EXPECT_EQ(job->status, JobStatus::failed);
  EXPECT_NE(job->error.find("resources.ranks 8 exceeds the 2 cores"), std::string::npos) << job->error;
}
