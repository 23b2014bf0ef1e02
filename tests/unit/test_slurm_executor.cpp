// The Slurm executor with a fake scheduler (issue 8): one job array per chunk, manifests, done
// markers ingested into the store, scancel of cancelled jobs, tasks Slurm ended without a marker,
// refused submissions; and the parsers of sbatch/squeue/scontrol output.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <functional>

#include "store/clock.hpp"
#include "store/h5_result.hpp"
#include "service/result_fixture.hpp"
#include "service/test_support.hpp"
#include "jobs/slurm_executor.hpp"
#include "store/store.hpp"

using namespace ccmpd::server;
using ccmpd::test::TempDir;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

class FakeSlurm final : public SlurmClient {
 public:
  struct Submission {
    std::string script, array;
    std::vector<std::string> args;
  };
  std::vector<Submission> submitted;
  std::vector<std::pair<std::string, int>> cancelled;
  std::map<int, std::string> task_states;
  bool refuse = false;
  ccmpd::Outcome<std::string> submit(const std::string& script, const std::string& array,
                                     const std::vector<std::string>& args) override {
    if (refuse) return ccmpd::Error{"", "sbatch: error: invalid partition specified: gpu", ccmpd::ErrorKind::io};
    submitted.push_back({script, array, args});
    return std::to_string(100 + submitted.size() - 1);
  }
  ccmpd::Outcome<std::map<int, std::string>> states(const std::string&) override { return task_states; }
  ccmpd::Outcome<bool> cancel(const std::string& job, int task) override {
    cancelled.emplace_back(job, task);
    return true;
  }
};

/// Stands in for `ccmpd run`: prints a result whose e_r depends on the spec's x.
class FakeEngine final : public Launcher {
 public:
  std::vector<LaunchSpec> launched;
  ChildResult run(const LaunchSpec& spec, ChildWatcher&) override {
    launched.push_back(spec);
    const json s = ccmpd::test::read_json(spec.argv[2]);
    ChildResult r;
    r.started = true;
    r.exit_code = s.value("x", 0) == 99 ? 1 : 0;
    r.err_tail = r.exit_code ? "ccmpd: run failed: singular matrix\n" : "";
    r.out = json{{"scene", "bar1d"}, {"e_r", {1e-3 * (s.value("x", 0) + 1)}}, {"sum_F", {-2e-7}}, {"sum_abs_F", {4e-4}},
                 {"code_version", "test"}, {"spec_sha256", "h"}, {"history", {{{"step", 0}, {"e_r", {{"scheme1", 0.25}}}}}}}
                .dump();
    r.wall_s = 0.5;
    r.cpu_s = 0.4;
    r.max_rss_kb = 1234;
    if (r.exit_code == 0) {  // the engine's result.h5 and result.xdmf in its --out directory
      fs::create_directories(spec.argv[4]);
      ccmpd::test::write_crack_result_file(spec.argv[4] + "/result.h5");
    }
    return r;
  }
};

struct SlurmTest : ::testing::Test {
  TempDir dir;
  FakeClock clock;
  std::unique_ptr<Store> store;
  FakeSlurm slurm;
  SlurmConfig config;
  std::vector<std::int64_t> jobs;

  void SetUp() override {
    store = std::move(*Store::open(dir / "db.sqlite", clock));
    config.shared_dir = dir / "shared";
    config.results_dir = dir / "results";
    fs::create_directories(config.results_dir);
    fs::create_directories(config.shared_dir + "/chunks");
    config.engine = "/opt/ccmpd/bin/ccmpd";
    config.chunk_size = 3;
    config.max_parallel = 2;
    config.grace_s = 30;
    config.time_limit_s = 600;
    for (int x = 0; x < 4; ++x)
      jobs.push_back(store->submit_job(NewJob{"h" + std::to_string(x), {{"scene", "bar1d"}, {"x", x}}, "bar1d"}, false).id);
  }
  std::string manifest(const FakeSlurm::Submission& s) const { return fs::path(s.script).parent_path().string() + "/manifest.json"; }
};

}  // namespace

TEST(SlurmParse, SbatchSqueueScontrol) {
  EXPECT_EQ(parse_sbatch_output("4711\n"), "4711");
  EXPECT_EQ(parse_sbatch_output("4711;cluster\n"), "4711");
  EXPECT_EQ(parse_sbatch_output("sbatch: error: Batch job submission failed\n"), "");
  const auto q = parse_squeue_output("7_0 RUNNING\n7_1 PENDING\n7_[2-5%2] PENDING\n17_3 RUNNING\n7_4 COMPLETED\n", "7");
  EXPECT_EQ(q, (std::map<int, std::string>{{0, "RUNNING"}, {1, "PENDING"}, {4, "COMPLETED"}}));
  const auto c = parse_scontrol_output(
      "JobId=12 ArrayJobId=11 ArrayTaskId=1 JobName=x JobState=CANCELLED Reason=None\n"
      "JobId=13 ArrayJobId=11 ArrayTaskId=2 JobName=x JobState=COMPLETED Reason=None\n"
      "JobId=20 ArrayJobId=19 ArrayTaskId=0 JobName=x JobState=RUNNING Reason=None\n", "11");
  EXPECT_EQ(c, (std::map<int, std::string>{{1, "CANCELLED"}, {2, "COMPLETED"}}));
  EXPECT_EQ(array_spec(6, 2), "0-5%2");
  EXPECT_EQ(array_spec(1, 0), "0-0");
}

TEST_F(SlurmTest, OneArrayPerChunkWithAManifest) {
  SlurmExecutor ex(dir / "db.sqlite", slurm, clock, config, "host:1:2");
  EXPECT_EQ(ex.dispatch_once(*store), 3);
  EXPECT_EQ(ex.dispatch_once(*store), 1);
  EXPECT_EQ(ex.dispatch_once(*store), 0);
  ASSERT_EQ(slurm.submitted.size(), 2u);
  EXPECT_EQ(slurm.submitted[0].array, "0-2%2");
  EXPECT_EQ(slurm.submitted[1].array, "0-0%2");
  const auto& args = slurm.submitted[0].args;
  EXPECT_NE(std::find(args.begin(), args.end(), "--time=10"), args.end());
  EXPECT_NE(std::find(args.begin(), args.end(), "--cpus-per-task=1"), args.end());
  const json m = ccmpd::test::read_json(manifest(slurm.submitted[0]));
  ASSERT_EQ(m["tasks"].size(), 3u);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(m["tasks"][i]["index"], i);
    EXPECT_EQ(m["tasks"][i]["job_id"], jobs[i]);
    EXPECT_EQ(m["tasks"][i]["attempt"], 1);
  }
  const std::string script = ccmpd::test::read_file(slurm.submitted[0].script);
  EXPECT_NE(script.find("'/opt/ccmpd/bin/ccmpd' slurm-task"), std::string::npos);
  for (auto id : jobs) EXPECT_EQ(store->job(id)->status, JobStatus::running);
  EXPECT_EQ(ex.active_chunks(), 2u);
}

TEST_F(SlurmTest, DoneMarkersAreIngestedCancelsScancelAndVanishedTasksFail) {
  config.chunk_size = 4;
  SlurmExecutor ex(dir / "db.sqlite", slurm, clock, config, "host:1:2");
  ASSERT_EQ(ex.dispatch_once(*store), 4);
  const std::string man = manifest(slurm.submitted.at(0));
  slurm.task_states = {{0, "RUNNING"}, {1, "RUNNING"}, {2, "PENDING"}, {3, "RUNNING"}};
  EXPECT_EQ(ex.follow_once(*store), 0);
  EXPECT_NE(store->job(jobs[0])->stage.find("slurm 100_0 RUNNING"), std::string::npos);

  // Task 0 finishes on a "node": the HDF5 file and the marker appear in the shared directory.
  FakeEngine engine;
  EXPECT_EQ(run_slurm_task(man, 0, "", engine), 0);
  ASSERT_EQ(engine.launched.size(), 1u);
  EXPECT_EQ(engine.launched[0].argv[0], "/opt/ccmpd/bin/ccmpd");
  EXPECT_EQ(engine.launched[0].argv[1], "run");
  const std::string chunk = fs::path(man).parent_path().string();
  EXPECT_TRUE(fs::exists(chunk + "/task-0/done.json"));
  // The server cancels job 2 (task 1).
  EXPECT_EQ(store->cancel_job(jobs[1]), CancelResult::cancelled);
  // Task 3 ends in Slurm without writing a marker (node failure).
  slurm.task_states = {{0, "COMPLETED"}, {1, "RUNNING"}, {2, "PENDING"}, {3, "NODE_FAIL"}};
  EXPECT_EQ(ex.follow_once(*store), 2);  // task 0 ingested, task 1 scancelled
  const auto j0 = store->job(jobs[0]);
  EXPECT_EQ(j0->status, JobStatus::succeeded);
  const auto r0 = store->result(jobs[0]);
  ASSERT_TRUE(r0);
  EXPECT_DOUBLE_EQ(r0->summary["e_r"][0].get<double>(), 1e-3);
  EXPECT_EQ(r0->stats.max_rss_kb, 1234);
  EXPECT_EQ(r0->h5_path, config.results_dir + "/j" + std::to_string(jobs[0]) + ".a1.h5");
  EXPECT_EQ(store->history(jobs[0]).size(), 1u);
  auto h5 = read_result_file(r0->h5_path);
  ASSERT_TRUE(h5) << ccmpd::format_errors(h5.errors());
  // The engine's file as it was written, with the attempt's attributes; its sidecar beside it.
  EXPECT_EQ((*h5)["format"], "ccmpd-result/2");
  EXPECT_EQ((*h5)["job_id"], jobs[0]);
  EXPECT_EQ((*h5)["attempt"], 1);
  EXPECT_EQ((*h5)["summary"]["max_rss_kb"], 1234);
  EXPECT_EQ((*h5)["steps"], json::array({0, 2}));
  EXPECT_TRUE(fs::exists(xdmf_path_of(r0->h5_path)));
  EXPECT_EQ(slurm.cancelled, (std::vector<std::pair<std::string, int>>{{"100", 1}}));
  EXPECT_EQ(store->job(jobs[1])->status, JobStatus::cancelled);
  EXPECT_EQ(store->job(jobs[3])->status, JobStatus::running);  // within the grace period

  clock.advance(31);
  EXPECT_EQ(ex.follow_once(*store), 1);
  EXPECT_EQ(store->job(jobs[3])->status, JobStatus::failed);
  EXPECT_NE(store->job(jobs[3])->error.find("NODE_FAIL"), std::string::npos);

  // Task 2 finally runs: the last marker ends the chunk.
  EXPECT_EQ(run_slurm_task(man, 2, "", engine), 0);
  EXPECT_EQ(ex.follow_once(*store), 1);
  EXPECT_EQ(store->job(jobs[2])->status, JobStatus::succeeded);
  EXPECT_DOUBLE_EQ(store->result(jobs[2])->summary["e_r"][0].get<double>(), 3e-3);
  EXPECT_EQ(ex.active_chunks(), 0u);
  EXPECT_FALSE(fs::exists(chunk));  // the finished chunk is removed
  EXPECT_EQ(store->result_count(), 2);
}

TEST_F(SlurmTest, EngineFailureReachesTheStore) {
  const auto bad = store->submit_job(NewJob{"h99", {{"scene", "bar1d"}, {"x", 99}}, "bar1d"}, false).id;
  config.chunk_size = 10;
  SlurmExecutor ex(dir / "db.sqlite", slurm, clock, config, "o");
  ASSERT_EQ(ex.dispatch_once(*store), 5);
  FakeEngine engine;
  const std::string man = manifest(slurm.submitted.at(0));
  EXPECT_EQ(run_slurm_task(man, 4, "", engine), 1);
  slurm.task_states = {{0, "PENDING"}, {1, "PENDING"}, {2, "PENDING"}, {3, "PENDING"}, {4, "FAILED"}};
  EXPECT_EQ(ex.follow_once(*store), 1);
  const auto j = store->job(bad);
  EXPECT_EQ(j->status, JobStatus::failed);
  EXPECT_NE(j->error.find("singular matrix"), std::string::npos);
}

TEST_F(SlurmTest, RefusedSubmissionFailsTheChunk) {
  slurm.refuse = true;
  SlurmExecutor ex(dir / "db.sqlite", slurm, clock, config, "o");
  EXPECT_EQ(ex.dispatch_once(*store), 0);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(store->job(jobs[i])->status, JobStatus::failed);
    EXPECT_NE(store->job(jobs[i])->error.find("invalid partition"), std::string::npos);
  }
  EXPECT_EQ(store->job(jobs[3])->status, JobStatus::queued);
  EXPECT_EQ(ex.active_chunks(), 0u);
}

TEST_F(SlurmTest, RecoverCancelsArraysOfAnEarlierServer) {
  {
    SlurmExecutor old(dir / "db.sqlite", slurm, clock, config, "old");
    ASSERT_EQ(old.dispatch_once(*store), 3);
  }  // never started: destroying it leaves the chunk on disk, as a kill -9 would
  SlurmExecutor ex(dir / "db.sqlite", slurm, clock, config, "new");
  EXPECT_EQ(ex.recover(), 1);
  EXPECT_EQ(slurm.cancelled, (std::vector<std::pair<std::string, int>>{{"100", -1}}));
  EXPECT_TRUE(fs::is_empty(config.shared_dir + "/chunks"));
}
