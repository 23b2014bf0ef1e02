// The SQLite store: dedupe by hash, claims, leases, requeue after expiry, results stored once,
// cancel, listing with a cursor, and persistence across reopen.
#include <gtest/gtest.h>

#include <sqlite3.h>

#include <atomic>
#include <chrono>
#include <thread>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "store/clock.hpp"
#include "studies/report.hpp"
#include "service/test_support.hpp"
#include "store/store.hpp"
#include "studies/service.hpp"

using namespace ccmpd::server;
using ccmpd::test::TempDir;

namespace {

NewJob job_with(const std::string& hash) {
  return NewJob{hash, {{"scene", "bar1d"}, {"tag", hash}}, "bar1d"};
}

ResultRecord record(double e_r) {
  ResultRecord r;
  r.summary = {{"e_r", {e_r}}, {"sum_F", {-1.0}}};
  r.result = {{"e_r", {e_r}}};
  r.h5_path = "/nowhere.h5";
  r.stats.wall_s = 0.5;
  r.stats.cpu_s = 0.25;
  r.stats.max_rss_kb = 1234;
  r.stats.exit_code = 0;
  r.history = nlohmann::json::array({{{"step", 0}, {"e_r", 0.1}}, {{"step", 1}, {"e_r", 0.2}}});
  return r;
}

struct StoreTest : ::testing::Test {
  TempDir dir;
  FakeClock clock;
  std::unique_ptr<Store> store;
  void SetUp() override {
    auto s = Store::open(dir / "db.sqlite", clock);
    ASSERT_TRUE(s.ok());
    store = std::move(*s);
  }
};

}  // namespace

TEST_F(StoreTest, SameHashGivesSameJobUnlessForced) {
  const auto a = store->submit_job(job_with("h1"), false);
  const auto b = store->submit_job(job_with("h1"), false);
  const auto c = store->submit_job(job_with("h2"), false);
  const auto d = store->submit_job(job_with("h1"), true);
  EXPECT_FALSE(a.existing);
  EXPECT_TRUE(b.existing);
  EXPECT_EQ(a.id, b.id);
  EXPECT_NE(a.id, c.id);
  EXPECT_FALSE(d.existing);
  EXPECT_NE(a.id, d.id);
  EXPECT_EQ(a.status, "queued");
}

TEST_F(StoreTest, FailedOrCancelledJobsAreNotReused) {
  const auto a = store->submit_job(job_with("h1"), false);
  ASSERT_EQ(store->cancel_job(a.id), CancelResult::cancelled);
  const auto b = store->submit_job(job_with("h1"), false);
  EXPECT_FALSE(b.existing);
  EXPECT_NE(a.id, b.id);
}

TEST_F(StoreTest, ClaimsTakeOldestFirstAndNeverTwice) {
  const auto a = store->submit_job(job_with("a"), false);
  const auto b = store->submit_job(job_with("b"), false);
  // A second connection to the same database, as a second worker would have.
  auto other = Store::open(dir / "db.sqlite", clock);
  ASSERT_TRUE(other.ok());
  auto c1 = store->claim("w1", 10);
  auto c2 = (*other)->claim("w2", 10);
  auto c3 = store->claim("w1", 10);
  ASSERT_TRUE(c1 && c2);
  EXPECT_FALSE(c3.has_value());
  EXPECT_EQ(c1->job_id, a.id);
  EXPECT_EQ(c2->job_id, b.id);
  EXPECT_EQ(c1->attempt, 1);
  EXPECT_EQ(c1->spec["tag"], "a");
  EXPECT_EQ(store->job(a.id)->status, JobStatus::running);
  EXPECT_EQ(store->job(a.id)->lease_owner, "w1");
  EXPECT_DOUBLE_EQ(store->job(a.id)->lease_expires, clock.now() + 10);
}

TEST_F(StoreTest, HeartbeatExtendsLeaseAndRecordsProgress) {
  store->submit_job(job_with("a"), false);
  auto c = store->claim("w1", 10);
  ASSERT_TRUE(c);
  clock.advance(8);
  EXPECT_TRUE(store->heartbeat(*c, 10, 0.3, "reactions"));
  clock.advance(8);  // 16 s after the claim: only alive thanks to the heartbeat
  EXPECT_EQ(store->requeue_expired(), 0);
  const auto j = store->job(c->job_id);
  EXPECT_EQ(j->status, JobStatus::running);
  EXPECT_DOUBLE_EQ(j->progress, 0.3);
  EXPECT_EQ(j->stage, "reactions");
}

TEST_F(StoreTest, ExpiredLeaseRequeuesAndTheOldAttemptCanStoreNothing) {
  const auto a = store->submit_job(job_with("a"), false);
  auto first = store->claim("dead-worker", 5);
  ASSERT_TRUE(first);
  clock.advance(6);
  EXPECT_EQ(store->requeue_expired(), 1);
  EXPECT_EQ(store->job(a.id)->status, JobStatus::queued);
  auto second = store->claim("w2", 5);
  ASSERT_TRUE(second);
  EXPECT_EQ(second->attempt, 2);
  // The first attempt comes back late: its heartbeat and its result are refused.
  EXPECT_FALSE(store->heartbeat(*first, 5, 0.5, "late"));
  EXPECT_FALSE(store->complete(*first, record(0.1)));
  EXPECT_TRUE(store->complete(*second, record(0.2)));
  EXPECT_EQ(store->result_count(), 1);
  EXPECT_EQ(store->result(a.id)->summary["e_r"][0], 0.2);
  const auto attempts = store->attempts(a.id);
  ASSERT_EQ(attempts.size(), 2u);
  EXPECT_EQ(attempts[0]["outcome"], "lease_expired");
  EXPECT_EQ(attempts[1]["outcome"], "succeeded");
}

TEST_F(StoreTest, LeaseExpiringOnEveryAttemptFailsTheJob) {
  const auto a = store->submit_job(job_with("a"), false, 2);
  for (int i = 0; i < 2; ++i) {
    ASSERT_TRUE(store->claim("w", 1));
    clock.advance(2);
    EXPECT_EQ(store->requeue_expired(), 1);
  }
  const auto j = store->job(a.id);
  EXPECT_EQ(j->status, JobStatus::failed);
  EXPECT_NE(j->error.find("lease expired"), std::string::npos);
  EXPECT_FALSE(store->claim("w", 1).has_value());
}

TEST_F(StoreTest, ResultIsStoredOnceWithHistory) {
  const auto a = store->submit_job(job_with("a"), false);
  auto c = store->claim("w", 10);
  ASSERT_TRUE(store->complete(*c, record(0.5)));
  EXPECT_FALSE(store->complete(*c, record(0.6)));  // a second completion changes nothing
  EXPECT_EQ(store->result_count(), 1);
  const auto j = store->job(a.id);
  EXPECT_EQ(j->status, JobStatus::succeeded);
  EXPECT_DOUBLE_EQ(j->progress, 1.0);
  const auto r = store->result(a.id);
  EXPECT_EQ(r->summary["e_r"][0], 0.5);
  EXPECT_EQ(r->stats.max_rss_kb, 1234);
  EXPECT_DOUBLE_EQ(r->stats.cpu_s, 0.25);
  const auto h = store->history(a.id);
  ASSERT_EQ(h.size(), 2u);
  EXPECT_EQ(h[1]["e_r"], 0.2);
}

TEST_F(StoreTest, CancelQueuedAndRunning) {
  const auto a = store->submit_job(job_with("a"), false);
  const auto b = store->submit_job(job_with("b"), false);
  auto c = store->claim("w", 10);  // takes a
  ASSERT_EQ(c->job_id, a.id);
  EXPECT_EQ(store->cancel_job(b.id), CancelResult::cancelled);
  EXPECT_EQ(store->cancel_job(a.id), CancelResult::cancelled);
  EXPECT_EQ(store->cancel_job(a.id), CancelResult::already_final);
  EXPECT_EQ(store->cancel_job(999), CancelResult::not_found);
  EXPECT_FALSE(store->heartbeat(*c, 10, 0.5, "x"));  // the worker learns of it and kills the child
  EXPECT_FALSE(store->complete(*c, record(0.1)));
  EXPECT_EQ(store->job(a.id)->status, JobStatus::cancelled);
  EXPECT_EQ(store->result_count(), 0);
}

TEST_F(StoreTest, FailRecordsTheReason) {
  const auto a = store->submit_job(job_with("a"), false);
  auto c = store->claim("w", 10);
  RunStats st;
  st.exit_code = 2;
  EXPECT_TRUE(store->fail(*c, "invalid spec: /grid/dx", st));
  EXPECT_EQ(store->job(a.id)->status, JobStatus::failed);
  EXPECT_EQ(store->job(a.id)->error, "invalid spec: /grid/dx");
  EXPECT_EQ(store->attempts(a.id)[0]["exit_code"], 2);
}

TEST_F(StoreTest, ReleaseGivesTheJobBackUncounted) {
  const auto a = store->submit_job(job_with("a"), false);
  auto c = store->claim("w", 10);
  EXPECT_TRUE(store->release(*c, "shutdown"));
  EXPECT_EQ(store->job(a.id)->status, JobStatus::queued);
  EXPECT_EQ(store->job(a.id)->attempts, 0);
  EXPECT_EQ(store->claim("w", 10)->attempt, 1);
}

TEST_F(StoreTest, ForeignLeasesEndOnRestart) {
  store->submit_job(job_with("a"), false);
  store->submit_job(job_with("b"), false);
  auto old = store->claim("host:1:100/w0", 1000);
  auto mine = store->claim("host:2:200/w0", 1000);
  EXPECT_EQ(store->expire_foreign_leases("host:2:200"), 1);
  EXPECT_EQ(store->requeue_expired(), 1);
  EXPECT_EQ(store->job(old->job_id)->status, JobStatus::queued);
  EXPECT_EQ(store->job(mine->job_id)->status, JobStatus::running);
}

TEST_F(StoreTest, ListingPagesWithACursorAndFilters) {
  for (int i = 0; i < 7; ++i) store->submit_job(job_with("h" + std::to_string(i)), false);
  store->cancel_job(2);
  JobFilter f;
  f.limit = 3;
  auto p1 = store->jobs(f);
  ASSERT_EQ(p1.size(), 3u);
  f.after_id = p1.back().id;
  auto p2 = store->jobs(f);
  ASSERT_EQ(p2.size(), 3u);
  EXPECT_EQ(p2.front().id, 4);
  f.after_id = p2.back().id;
  EXPECT_EQ(store->jobs(f).size(), 1u);
  JobFilter cancelled;
  cancelled.status = JobStatus::cancelled;
  auto c = store->jobs(cancelled);
  ASSERT_EQ(c.size(), 1u);
  EXPECT_EQ(c[0].id, 2);
}

TEST_F(StoreTest, StudiesReuseJobsAndCount) {
  const auto lone = store->submit_job(job_with("p1"), false);
  std::vector<StudyPointInput> points = {{{{"/x", 1}}, job_with("p0")}, {{{"/x", 2}}, job_with("p1")}};
  const auto s = store->submit_study("study-hash", {{"mode", "zip"}}, "zip", points, false);
  const auto again = store->submit_study("study-hash", {{"mode", "zip"}}, "zip", points, false);
  EXPECT_TRUE(again.existing);
  EXPECT_EQ(again.id, s.id);
  const auto rows = store->study_points(s.id);
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1].job.id, lone.id);  // the equal job was reused
  EXPECT_EQ(rows[0].values["/x"], 1);
  auto counts = store->study_counts(s.id);
  EXPECT_EQ(counts["queued"], 2);
  EXPECT_EQ(store->cancel_study(s.id), 2);
  EXPECT_EQ(store->study_counts(s.id)["cancelled"], 2);
  JobFilter f;
  f.study = s.id;
  EXPECT_EQ(store->jobs(f).size(), 2u);
}

// A status page reads each point's summary and run figures, not its result document.
TEST_F(StoreTest, StudyPointsReadTheSummaryWithoutTheResultDocumentWhenAsked) {
  std::vector<StudyPointInput> points = {{{{"/x", 1}}, job_with("q0")}, {{{"/x", 2}}, job_with("q1")}};
  const auto s = store->submit_study("summary-study", {{"mode", "zip"}}, "zip", points, false);
  auto c = store->claim("w", 10);
  ASSERT_TRUE(store->complete(*c, record(0.75)));
  const auto full = store->study_points(s.id);
  const auto brief = store->study_points(s.id, 0, -1, Store::ResultDetail::summary);
  ASSERT_EQ(full.size(), 2u);
  ASSERT_EQ(brief.size(), 2u);
  ASSERT_TRUE(full[0].result && brief[0].result);
  EXPECT_EQ(full[0].result->result["e_r"][0], 0.75);
  EXPECT_TRUE(brief[0].result->result.is_null());
  EXPECT_EQ(brief[0].result->summary["e_r"][0], 0.75);
  EXPECT_DOUBLE_EQ(brief[0].result->stats.cpu_s, 0.25);
  EXPECT_EQ(brief[0].result->stats.max_rss_kb, 1234);
  EXPECT_FALSE(brief[1].result);  // the second point has no result yet
  EXPECT_EQ(brief[1].job.status, JobStatus::queued);
}

// Reads use their own connection: while a write waits for SQLite's write lock (held here by
// another connection, as a long commit would hold it), job and study reads still answer, from the
// last committed state, and the write goes through once the lock is free.
TEST_F(StoreTest, ReadsDoNotWaitForAWriteInProgress) {
  std::vector<StudyPointInput> points = {{{{"/x", 1}}, job_with("r0")}};
  const auto s = store->submit_study("read-study", {{"mode", "zip"}}, "zip", points, false);
  const auto id = store->study_points(s.id)[0].job.id;
  sqlite3* other = nullptr;
  ASSERT_EQ(sqlite3_open((dir / "db.sqlite").c_str(), &other), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(other, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK);
  std::atomic<bool> written{false};
  std::thread writer([&] {
    store->submit_job(job_with("r1"), false);  // waits for the write lock (busy time-out 10 s)
    written = true;
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  const auto t0 = std::chrono::steady_clock::now();
  const auto job = store->job(id);
  const auto rows = store->study_points(s.id);
  const auto counts = store->study_counts(s.id);
  const double read_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_FALSE(written) << "the write did not wait for the lock: the test proves nothing";
  ASSERT_TRUE(job);
  EXPECT_EQ(job->status, JobStatus::queued);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(counts.at("queued"), 1);
  EXPECT_LT(read_s, 1.0);
  ASSERT_EQ(sqlite3_exec(other, "COMMIT", nullptr, nullptr, nullptr), SQLITE_OK);
  writer.join();
  sqlite3_close(other);
  EXPECT_TRUE(written);
  JobFilter all;
  EXPECT_EQ(store->jobs(all).size(), 2u);  // the second job, once the lock was free
}

// data_version moves with every commit, this Store's or another connection's, and only then.
TEST_F(StoreTest, DataVersionMovesExactlyWithCommits) {
  const auto v0 = store->data_version();
  ASSERT_TRUE(v0);
  store->submit_job(job_with("v1"), false);
  const auto v1 = store->data_version();
  ASSERT_TRUE(v1);
  EXPECT_NE(*v1, *v0);
  JobFilter all;
  EXPECT_EQ(store->jobs(all).size(), 1u);  // reads commit nothing
  EXPECT_EQ(store->data_version(), v1);
  EXPECT_EQ(store->data_version(), v1);
  auto other = Store::open(dir / "db.sqlite", clock);  // a worker's connection
  ASSERT_TRUE(other.ok());
  EXPECT_EQ(store->data_version(), v1);
  ASSERT_TRUE((*other)->claim("worker", 30.0));
  const auto v2 = store->data_version();
  ASSERT_TRUE(v2);
  EXPECT_NE(*v2, *v1);
  EXPECT_EQ(store->job(store->jobs(all)[0].id)->status, JobStatus::running);
  EXPECT_EQ(store->data_version(), v2);
  // Asking holds no read transaction open: a truncating checkpoint is not kept busy by it.
  sqlite3* raw = nullptr;
  ASSERT_EQ(sqlite3_open((dir / "db.sqlite").c_str(), &raw), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(raw, "PRAGMA wal_checkpoint(TRUNCATE)", -1, &st, nullptr), SQLITE_OK);
  ASSERT_EQ(sqlite3_step(st), SQLITE_ROW);
  EXPECT_EQ(sqlite3_column_int(st, 0), 0) << "the checkpoint was blocked by a reader";
  sqlite3_finalize(st);
  sqlite3_close(raw);
}

// A database that a newer ccmpd migrated (schema 4) is refused with a reason, and left unchanged.
TEST(StorePersistence, ADatabaseOfANewerSchemaIsRefused) {
  TempDir dir;
  FakeClock clock;
  {
    auto s = Store::open(dir / "db.sqlite", clock);
    ASSERT_TRUE(s.ok());
    (*s)->submit_job(job_with("kept"), false);
  }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir / "db.sqlite").c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "UPDATE meta SET value = '4' WHERE key = 'schema_version'", nullptr, nullptr, nullptr), SQLITE_OK);
  auto again = Store::open(dir / "db.sqlite", clock);
  ASSERT_FALSE(again.ok());
  EXPECT_NE(again.errors().front().reason.find("schema 4, newer than this ccmpd's 3"), std::string::npos)
      << again.errors().front().reason;
  sqlite3_stmt* st = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(db, "SELECT value FROM meta WHERE key = 'schema_version'", -1, &st, nullptr), SQLITE_OK);
  ASSERT_EQ(sqlite3_step(st), SQLITE_ROW);
  EXPECT_STREQ(reinterpret_cast<const char*>(sqlite3_column_text(st, 0)), "4");
  sqlite3_finalize(st);
  sqlite3_close(db);
}

TEST(StorePersistence, StateSurvivesReopen) {
  TempDir dir;
  FakeClock clock;
  std::int64_t id = 0;
  {
    auto s = Store::open(dir / "db.sqlite", clock);
    id = (*s)->submit_job(job_with("a"), false).id;
    auto c = (*s)->claim("w", 10);
    ASSERT_TRUE((*s)->complete(*c, record(0.7)));
  }
  auto s = Store::open(dir / "db.sqlite", clock);
  ASSERT_TRUE(s.ok());
  EXPECT_EQ((*s)->job(id)->status, JobStatus::succeeded);
  EXPECT_EQ((*s)->result(id)->summary["e_r"][0], 0.7);
  EXPECT_TRUE((*s)->healthy());
}

// A job deduplicated into two studies is shared: cancelling one study cancels only the jobs no
// other (not cancelled) study needs; cancelling the other then cancels the rest.
TEST_F(StoreTest, CancellingAStudyKeepsTheJobsAnotherStudyShares) {
  std::vector<StudyPointInput> a = {{{{"/x", 0}}, job_with("p0")}, {{{"/x", 1}}, job_with("p1")}};
  std::vector<StudyPointInput> b = {{{{"/x", 1}}, job_with("p1")}, {{{"/x", 2}}, job_with("p2")}};
  const auto sa = store->submit_study("study-a", {{"mode", "zip"}}, "zip", a, false);
  const auto sb = store->submit_study("study-b", {{"mode", "zip"}}, "zip", b, false);
  const auto pa = store->study_points(sa.id), pb = store->study_points(sb.id);
  ASSERT_EQ(pa[1].job.id, pb[0].job.id);  // p1 is one job in both
  int kept = -1;
  EXPECT_EQ(store->cancel_study(sa.id, &kept), 1);
  EXPECT_EQ(kept, 1);
  EXPECT_EQ(store->job(pa[0].job.id)->status, JobStatus::cancelled);
  EXPECT_EQ(store->job(pa[1].job.id)->status, JobStatus::queued);  // study b still needs it
  EXPECT_EQ(store->study_counts(sb.id)["queued"], 2);
  EXPECT_EQ(store->cancel_study(sb.id, &kept), 2);
  EXPECT_EQ(kept, 0);
  EXPECT_EQ(store->job(pa[1].job.id)->status, JobStatus::cancelled);
  EXPECT_EQ(store->study_counts(sb.id)["cancelled"], 2);
  // A running shared job keeps running for the other study, and its attempt too.
  std::vector<StudyPointInput> c = {{{{"/x", 3}}, job_with("p3")}};
  const auto sc = store->submit_study("study-c", {{"mode", "zip"}}, "zip", c, false);
  const auto sd = store->submit_study("study-d", {{"mode", "zip"}}, "zip", c, false);
  auto claim = store->claim("w", 30);
  ASSERT_TRUE(claim);
  EXPECT_EQ(store->cancel_study(sc.id), 0);
  EXPECT_TRUE(store->heartbeat(*claim, 30, 0.5, "x"));
  EXPECT_EQ(store->cancel_study(sd.id), 1);
  EXPECT_FALSE(store->heartbeat(*claim, 30, 0.5, "x"));
  EXPECT_EQ(store->attempts(claim->job_id)[0]["outcome"], "cancelled");
}

// Cancelling a study of 10,000 points is one transaction: well under 2 s.
TEST_F(StoreTest, CancellingALargeStudyIsOneQuickTransaction) {
  std::vector<StudyPointInput> points;
  for (int i = 0; i < 10000; ++i) points.push_back({{{"/x", i}}, job_with("big" + std::to_string(i))});
  const auto s = store->submit_study("big", {{"mode", "zip"}}, "zip", points, false);
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(store->claim("w", 30));
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(store->cancel_study(s.id), 10000);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("cancel_study of 10000 points (3 running): %.3f s\n", took);
  EXPECT_LT(took, 2.0);
  EXPECT_EQ(store->study_counts(s.id)["cancelled"], 10000);
  const auto page = store->study_points(s.id, 9998, 10);
  ASSERT_EQ(page.size(), 2u);
  EXPECT_EQ(page[0].point, 9998);
}

// A transient failure requeues the job behind a backoff (not claimable before it ends) while
// attempts are left, and fails it with the reason once they are spent.
TEST_F(StoreTest, RetryOrFailRequeuesBehindABackoffUntilAttemptsAreSpent) {
  const auto j = store->submit_job(job_with("r"), false, 2);
  auto first = store->claim("w", 30);
  ASSERT_TRUE(first);
  EXPECT_EQ(store->retry_or_fail(*first, "killed by signal 9 (SIGKILL)", {}, 5.0), RetryResult::requeued);
  auto job = store->job(j.id);
  EXPECT_EQ(job->status, JobStatus::queued);
  EXPECT_EQ(job->error, "attempt 1 of 2: killed by signal 9 (SIGKILL)");
  EXPECT_FALSE(store->claim("w", 30));  // backoff
  clock.advance(5.1);
  auto second = store->claim("w", 30);
  ASSERT_TRUE(second);
  EXPECT_EQ(second->attempt, 2);
  EXPECT_EQ(store->retry_or_fail(*first, "late", {}, 0), RetryResult::lost);  // the old attempt's lease is gone
  EXPECT_EQ(store->retry_or_fail(*second, "No space left on device (ENOSPC)", {}, 5.0), RetryResult::failed);
  job = store->job(j.id);
  EXPECT_EQ(job->status, JobStatus::failed);
  EXPECT_EQ(job->error, "No space left on device (ENOSPC) (on every one of 2 attempts)");
  const auto attempts = store->attempts(j.id);
  ASSERT_EQ(attempts.size(), 2u);
  EXPECT_EQ(attempts[0]["outcome"], "retried");
  EXPECT_EQ(attempts[1]["outcome"], "failed");
}

TEST_F(StoreTest, RetryFailedPointsGivesOnlyThoseANewJob) {
  std::vector<StudyPointInput> points = {{{{"/x", 0}}, job_with("f0")}, {{{"/x", 1}}, job_with("f1")}};
  const auto s = store->submit_study("retry", {{"mode", "zip"}}, "zip", points, false);
  auto claim = store->claim("w", 30);
  ASSERT_TRUE(claim);
  ASSERT_TRUE(store->fail(*claim, "boom", {}));
  const auto before = store->study_points(s.id);
  EXPECT_EQ(store->retry_failed_points(s.id), 1);
  const auto after = store->study_points(s.id);
  EXPECT_NE(after[0].job.id, before[0].job.id);
  EXPECT_EQ(after[0].job.status, JobStatus::queued);
  EXPECT_EQ(after[0].job.spec_hash, before[0].job.spec_hash);
  EXPECT_EQ(after[1].job.id, before[1].job.id);
  EXPECT_EQ(store->job(before[0].job.id)->status, JobStatus::failed);
  EXPECT_EQ(store->retry_failed_points(s.id), 0);
}

TEST_F(StoreTest, WriteProbeCommits) { EXPECT_EQ(store->write_probe(), ""); }

// A restart removes result files no stored result names, and the XDMF sidecars beside them; the
// sidecar of a stored file and other files stay.
TEST(DataDirectory, OrphanResultsGoWithTheirSidecars) {
  TempDir dir;
  auto data = DataDir::open(dir / "data");
  ASSERT_TRUE(data.ok());
  const std::string r = (*data)->results_dir();
  std::filesystem::create_directories(r);
  for (const char* f : {"j1.a1.h5", "j1.a1.xdmf", "j2.a1.h5", "j2.a1.xdmf", "j3.a1.xdmf", "notes.txt"}) std::ofstream(r + "/" + f) << "x";
  EXPECT_EQ((*data)->remove_orphan_results({r + "/j1.a1.h5"}), 3);
  namespace fs = std::filesystem;
  EXPECT_TRUE(fs::exists(r + "/j1.a1.h5"));
  EXPECT_TRUE(fs::exists(r + "/j1.a1.xdmf"));
  EXPECT_FALSE(fs::exists(r + "/j2.a1.h5"));
  EXPECT_FALSE(fs::exists(r + "/j2.a1.xdmf"));
  EXPECT_FALSE(fs::exists(r + "/j3.a1.xdmf"));
  EXPECT_TRUE(fs::exists(r + "/notes.txt"));
  // Temporary files of a write a crash interrupted go at start-up too.
  for (const char* f : {"j4.a1.h5.tmp", "j4.a1.xdmf.tmp.123.0", "j5.a1.h5.tmp.77.3"}) std::ofstream(r + "/" + f) << "x";
  (*data)->clean_scratch();
  EXPECT_FALSE(fs::exists(r + "/j4.a1.h5.tmp"));
  EXPECT_FALSE(fs::exists(r + "/j4.a1.xdmf.tmp.123.0"));
  EXPECT_FALSE(fs::exists(r + "/j5.a1.h5.tmp.77.3"));
  EXPECT_TRUE(fs::exists(r + "/j1.a1.h5"));
}
