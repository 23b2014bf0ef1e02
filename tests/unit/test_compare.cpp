// Comparisons against a baseline (issue 8): tolerances, verdicts per point and metric, accuracy
// and run-time regressions apart, snapshots from the store, baselines, the HTML report.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <set>

#include "reports/baseline.hpp"
#include "store/clock.hpp"
#include "reports/compare.hpp"
#include "service/test_support.hpp"
#include "store/store.hpp"

using namespace ccmpd::server;
using ccmpd::test::TempDir;
using nlohmann::json;

namespace {

json point(int index, double x1, std::vector<double> e_r, std::vector<double> sum_f, double wall, json history = nullptr) {
  json p = {{"point", index}, {"values", {{"/displacement/params/X1", x1}}}, {"job", "j" + std::to_string(index + 1)},
            {"status", "succeeded"}, {"spec_sha256", "hash" + std::to_string(index)}, {"code_version", "v1"},
            {"e_r", e_r}, {"sum_F", sum_f}, {"wall_s", wall}};
  if (!history.is_null()) p["history"] = history;
  return p;
}

json snapshot(const std::string& study_name, json points) {
  json s = {{"study", "s1"}, {"name", study_name}, {"code_versions", {"v1"}}, {"points", points}};
  return snapshot_document({s});
}

json history(int steps, double scale, int bad_step = -1, double bad = 0.0) {
  json h = json::array();
  for (int i = 0; i < steps; ++i) {
    double e1 = scale * (i + 1) * 1e-3;
    if (i == bad_step) e1 += bad;
    h.push_back({{"step", i}, {"F_C", -1000.0 * i}, {"e_r", {{"scheme1", e1}, {"scheme2", 2 * e1}}}, {"crack_tip", {10.0, 0.1 * i}}});
  }
  return h;
}

Tolerances tight() {
  Tolerances t;
  t.fallback = {1e-9, 0.0};
  t.run_time = {1.5, 0.5};
  return t;
}

}  // namespace

TEST(Tolerance, BoundIsAtolPlusRtolTimesBaseline) {
  const Tolerance t{0.5, 0.0};
  EXPECT_FALSE(within(2.0, 1.0, t));  // |1| > 0.5 * |baseline 1|
  EXPECT_TRUE(within(1.0, 2.0, t));   // |1| <= 0.5 * |baseline 2|
  const Tolerance a{0.0, 1e-3};
  EXPECT_TRUE(within(1.0 + 0.999e-3, 1.0, a));
  EXPECT_FALSE(within(1.0 + 1.001e-3, 1.0, a));
  const Tolerance both{1e-2, 1e-3};
  EXPECT_TRUE(within(10.0 + 0.1 + 0.0009, 10.0, both));  // allowed 0.101
  EXPECT_FALSE(within(10.0 + 0.1 + 0.0011, 10.0, both));
  EXPECT_TRUE(within(-3.0, -3.0, Tolerance{0.0, 0.0}));
}

TEST(Tolerance, NaNsAndInfinities) {
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  const Tolerance t{1.0, 1.0};
  EXPECT_TRUE(within(nan, nan, t));
  EXPECT_FALSE(within(nan, 1.0, t));
  EXPECT_FALSE(within(1.0, nan, t));
  EXPECT_TRUE(within(inf, inf, t));
  EXPECT_FALSE(within(inf, 1e300, t));
}

TEST(Tolerance, LookupTakesTheLongestPrefixAtDots) {
  Tolerances t;
  t.fallback = {1e-9, 0};
  t.metrics["history"] = {1e-6, 0};
  t.metrics["history.e_r"] = {1e-3, 0};
  t.metrics["e_r.1"] = {0.1, 0};
  EXPECT_EQ(t.lookup("history.e_r.scheme1").rtol, 1e-3);
  EXPECT_EQ(t.lookup("history.F_C").rtol, 1e-6);
  EXPECT_EQ(t.lookup("history.e_rx").rtol, 1e-6);  // not a '.' boundary
  EXPECT_EQ(t.lookup("e_r.1").rtol, 0.1);
  EXPECT_EQ(t.lookup("e_r.0").rtol, 1e-9);
  EXPECT_EQ(t.lookup("sum_F.0").rtol, 1e-9);
}

TEST(Tolerance, ParseFillsFromDefaultAndNamesBadKeys) {
  auto ok = parse_tolerances(json::parse(R"({"default": {"rtol": 1e-8, "atol": 1e-14},
      "metrics": {"e_r": {"rtol": 1e-4}}, "run_time": {"max_ratio": 2.0, "min_seconds": 1.0}})"));
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->lookup("e_r.0").rtol, 1e-4);
  EXPECT_EQ(ok->lookup("e_r.0").atol, 1e-14);  // from the default
  EXPECT_EQ(ok->lookup("sum_F.0").rtol, 1e-8);
  EXPECT_EQ(ok->run_time.max_ratio, 2.0);

  auto bad = parse_tolerances(json::parse(R"({"metrics": {"e_r": {"rtol": -1, "tol": 1}}, "run_time": {"max_ratio": 0.5}, "x": 1})"));
  ASSERT_FALSE(bad);
  std::set<std::string> pointers;
  for (const auto& e : bad.errors()) pointers.insert(e.pointer);
  EXPECT_TRUE(pointers.count("/metrics/e_r/rtol"));
  EXPECT_TRUE(pointers.count("/metrics/e_r/tol"));
  EXPECT_TRUE(pointers.count("/run_time/max_ratio"));
  EXPECT_TRUE(pointers.count("/x"));
  EXPECT_TRUE(parse_tolerances(json()));  // null: the built-in defaults
}

TEST(Compare, IdenticalSnapshotsPass) {
  const json s = snapshot("table2", {point(0, 0.5, {1e-3}, {-2e-7}, 1.0), point(1, 12, {2e-3}, {4e-7}, 1.0)});
  const json c = compare_snapshots(s, s, tight());
  EXPECT_EQ(c["verdict"], "pass");
  EXPECT_EQ(c["run_time_verdict"], "pass");
  EXPECT_EQ(c["counts"]["metrics_checked"], 4);  // e_r.0 and sum_F.0 of two points
  EXPECT_EQ(c["counts"]["metrics_failed"], 0);
  EXPECT_EQ(comparison_exit_code(c, true), 0);
}

TEST(Compare, AccuracyAndRunTimeRegressionsAreReportedApart) {
  const json base = snapshot("table2", {point(0, 0.5, {1e-3}, {-2e-7}, 2.0), point(1, 12, {2e-3}, {4e-7}, 2.0)});
  // Point 0: three times slower, same numbers. Point 1: e_r off by 1e-6 relative, as fast.
  const json cand = snapshot("table2", {point(0, 0.5, {1e-3}, {-2e-7}, 6.0), point(1, 12, {2e-3 * (1 + 1e-6)}, {4e-7}, 2.0)});
  Tolerances t = tight();
  const json c = compare_snapshots(base, cand, t);
  EXPECT_EQ(c["verdict"], "accuracy_regression");
  EXPECT_EQ(c["run_time_verdict"], "run_time_regression");
  ASSERT_EQ(c["accuracy_regressions"].size(), 1u);
  EXPECT_EQ(c["accuracy_regressions"][0]["point"], 1);
  EXPECT_EQ(c["accuracy_regressions"][0]["metric"], "e_r.0");
  EXPECT_NEAR(c["accuracy_regressions"][0]["abs_diff"].get<double>(), 2e-9, 1e-15);
  ASSERT_EQ(c["run_time_regressions"].size(), 1u);
  EXPECT_EQ(c["run_time_regressions"][0]["point"], 0);
  EXPECT_DOUBLE_EQ(c["run_time_regressions"][0]["ratio"].get<double>(), 3.0);
  const json& pts = c["studies"][0]["points"];
  EXPECT_EQ(pts[0]["verdict"], "pass");  // slower is not an accuracy regression
  EXPECT_EQ(pts[1]["verdict"], "accuracy_regression");
  EXPECT_EQ(comparison_exit_code(c, false), 1);

  // Loosen e_r only: the accuracy verdict passes, the run-time one still fails.
  t.metrics["e_r"] = {1e-5, 0.0};
  const json loose = compare_snapshots(base, cand, t);
  EXPECT_EQ(loose["verdict"], "pass");
  EXPECT_EQ(loose["run_time_verdict"], "run_time_regression");
  EXPECT_EQ(comparison_exit_code(loose, false), 0);
  EXPECT_EQ(comparison_exit_code(loose, true), 4);
}

TEST(Compare, ShortRunsAreNotTimed) {
  const json base = snapshot("t", {point(0, 1, {1e-3}, {1e-7}, 0.01)});
  const json cand = snapshot("t", {point(0, 1, {1e-3}, {1e-7}, 0.04)});
  const json c = compare_snapshots(base, cand, tight());
  EXPECT_EQ(c["run_time_verdict"], "pass");
  EXPECT_FALSE(c["studies"][0]["points"][0]["run_time"]["timed"].get<bool>());
  EXPECT_DOUBLE_EQ(c["studies"][0]["points"][0]["run_time"]["ratio"].get<double>(), 4.0);
}

TEST(Compare, HistoryPerStepFindsTheStepAndKey) {
  const json base = snapshot("crack", {point(0, 1, {0.1}, {1.0}, 1.0, history(10, 1.0))});
  const json cand = snapshot("crack", {point(0, 1, {0.1}, {1.0}, 1.0, history(10, 1.0, 6, 1e-6))});
  const json c = compare_snapshots(base, cand, tight());
  EXPECT_EQ(c["verdict"], "accuracy_regression");
  // history() perturbs e1 at step 6 before scheme2 = 2 * e1: both keys fail there, nothing else.
  std::set<std::string> failed;
  for (const auto& a : c["accuracy_regressions"]) {
    failed.insert(a["metric"].get<std::string>());
    EXPECT_EQ(a["step"], 6);
    EXPECT_EQ(a["failed_steps"], 1);
  }
  EXPECT_EQ(failed, (std::set<std::string>{"history.e_r.scheme1", "history.e_r.scheme2"}));
  // Every numeric key per step was checked: step, F_C, e_r.scheme1, e_r.scheme2, crack_tip.0, crack_tip.1.
  EXPECT_EQ(c["studies"][0]["points"][0]["history"].size(), 6u);

  // Tolerate 1e-3 on the e_r history only: passes.
  Tolerances t = tight();
  t.metrics["history.e_r"] = {1e-3, 0.0};
  EXPECT_EQ(compare_snapshots(base, cand, t)["verdict"], "pass");

  // A different step count is a regression of its own.
  const json shorter = snapshot("crack", {point(0, 1, {0.1}, {1.0}, 1.0, history(9, 1.0))});
  const json s = compare_snapshots(base, shorter, tight());
  EXPECT_EQ(s["verdict"], "accuracy_regression");
  EXPECT_EQ(s["accuracy_regressions"][0]["metric"], "history.steps");
}

TEST(Compare, MissingAndFailedPointsAreAccuracyRegressions) {
  const json base = snapshot("t", {point(0, 1, {1e-3}, {1e-7}, 1), point(1, 2, {1e-3}, {1e-7}, 1), point(2, 3, {1e-3}, {1e-7}, 1)});
  json failed = point(1, 2, {}, {}, 0);
  failed["status"] = "failed";
  failed["error"] = "run failed (exit 1): singular matrix";
  // Point 2 (X1 = 3) is gone; X1 = 4 is new.
  const json cand = snapshot("t", {point(0, 1, {1e-3}, {1e-7}, 1), failed, point(2, 4, {1e-3}, {1e-7}, 1)});
  const json c = compare_snapshots(base, cand, tight());
  EXPECT_EQ(c["verdict"], "accuracy_regression");
  ASSERT_EQ(c["accuracy_regressions"].size(), 2u);
  EXPECT_EQ(c["accuracy_regressions"][0]["metric"], "status");
  EXPECT_NE(c["accuracy_regressions"][0]["reason"].get<std::string>().find("singular matrix"), std::string::npos);
  EXPECT_EQ(c["accuracy_regressions"][1]["metric"], "point");
  EXPECT_EQ(c["studies"][0]["new_points"].size(), 1u);
  EXPECT_EQ(c["counts"]["points_with_accuracy_regression"], 2);
}

TEST(Compare, StudiesAreMatchedByName) {
  const json a = point(0, 1, {1e-3}, {1e-7}, 1);
  json b1 = {{"study", "s1"}, {"name", "table2"}, {"points", {a}}};
  json b2 = {{"study", "s2"}, {"name", "table3"}, {"points", {a}}};
  json c2 = {{"study", "s9"}, {"name", "table3"}, {"points", {a}}};
  json c1 = {{"study", "s8"}, {"name", "table2"}, {"points", {point(0, 1, {2e-3}, {1e-7}, 1)}}};
  const json c = compare_snapshots(snapshot_document({b1, b2}), snapshot_document({c2, c1}), tight());
  EXPECT_EQ(c["studies"][0]["candidate_study"], "s8");
  EXPECT_EQ(c["studies"][0]["verdict"], "accuracy_regression");
  EXPECT_EQ(c["studies"][1]["candidate_study"], "s9");
  EXPECT_EQ(c["studies"][1]["verdict"], "pass");
  const json missing = compare_snapshots(snapshot_document({b1, b2}), snapshot_document({c2}), tight());
  EXPECT_EQ(missing["accuracy_regressions"][0]["metric"], "study");
}

TEST(CompareHtml, SelfContainedWithPlots) {
  const json base = snapshot("crack", {point(0, 1, {0.1}, {1.0}, 1.0, history(5, 1.0))});
  const json cand = snapshot("crack", {point(0, 1, {0.2}, {1.0}, 3.0, history(5, 1.0, 2, 1.0))});
  Tolerances t = tight();
  t.metrics["history.F_C"] = {1e-3, 1.0};
  const std::string html = comparison_html(compare_snapshots(base, cand, t));
  EXPECT_NE(html.find("<tr><td>history.F_C</td><td>0.001</td><td>1</td></tr>"), std::string::npos);
  EXPECT_NE(html.find("<svg"), std::string::npos);
  EXPECT_NE(html.find("ACCURACY REGRESSION"), std::string::npos);
  EXPECT_NE(html.find("RUN-TIME REGRESSION"), std::string::npos);
  EXPECT_NE(html.find("history.e_r.scheme1 (OUT OF TOLERANCE)"), std::string::npos);
  // No external assets: no scripts, stylesheets or images fetched from anywhere.
  for (const char* bad : {"<script", "<link", "src=", "url(", "@import"}) EXPECT_EQ(html.find(bad), std::string::npos) << bad;
  std::string rest = html;
  std::size_t at = 0;
  while ((at = rest.find("http", at)) != std::string::npos) {
    EXPECT_EQ(rest.compare(at, 26, "http://www.w3.org/2000/svg"), 0) << rest.substr(at, 40);
    ++at;
  }
}

// ---------------------------------------------------------------- store-backed snapshots and baselines

namespace {

struct BaselineTest : ::testing::Test {
  TempDir dir;
  FakeClock clock;
  std::unique_ptr<Store> store;
  std::unique_ptr<BaselineStore> baselines;

  void SetUp() override {
    store = std::move(*Store::open(dir / "db.sqlite", clock));
    baselines = std::move(*BaselineStore::open(dir / "db.sqlite", clock));
  }

  /// A two-point study; complete_all stores a result for each point (e_r = 1e-3 * (point + 1)).
  std::int64_t study(bool complete_all) {
    std::vector<StudyPointInput> pts;
    for (int i = 0; i < 2; ++i)
      pts.push_back({json{{"/x", i}}, NewJob{"hash" + std::to_string(i), {{"scene", "bar1d"}, {"x", i}}, "bar1d"}});
    const auto id = store->submit_study("study-hash", {{"name", "demo"}, {"base", json::object()}}, "zip", pts, true).id;
    const int n = complete_all ? 2 : 1;
    for (int i = 0; i < n; ++i) {
      auto c = store->claim("w", 30);
      ResultRecord rec;
      rec.result = {{"e_r", {1e-3 * (c->job_id % 2 + 1)}}, {"sum_F", {1e-7}}, {"code_version", "abc123"},
                    {"history", {{{"step", 0}, {"e_r", {{"scheme1", 0.5}}}}}}};
      rec.summary = {{"e_r", rec.result["e_r"]}, {"sum_F", rec.result["sum_F"]}};
      rec.h5_path = "/dev/null";
      rec.stats.wall_s = 1.5;
      EXPECT_TRUE(store->complete(*c, rec));
    }
    return id;
  }
};

}  // namespace

TEST_F(BaselineTest, SnapshotKeepsHashesVersionsAndHistory) {
  const auto id = study(true);
  auto snap = snapshot_of(*store, {id}, true);
  ASSERT_TRUE(snap);
  const json& s = (*snap)["studies"][0];
  EXPECT_EQ(s["name"], "demo");
  EXPECT_EQ((*snap)["code_versions"], json({"abc123"}));
  ASSERT_EQ(s["points"].size(), 2u);
  EXPECT_EQ(s["points"][1]["spec_sha256"], "hash1");
  EXPECT_EQ(s["points"][0]["history"][0]["e_r"]["scheme1"], 0.5);
  EXPECT_DOUBLE_EQ(s["points"][0]["wall_s"].get<double>(), 1.5);
  EXPECT_TRUE(snapshot_complete(*snap).empty());
}

TEST_F(BaselineTest, UnfinishedStudiesAreRefused) {
  const auto id = study(false);
  auto snap = snapshot_of(*store, {id}, true);
  ASSERT_FALSE(snap);
  EXPECT_EQ(snap.errors()[0].kind, ccmpd::ErrorKind::resource);
  auto made = create_baseline(*store, *baselines, {{"name", "main"}, {"study", "s" + std::to_string(id)}});
  ASSERT_FALSE(made);
  EXPECT_FALSE(baselines->get("main").has_value());
}

TEST_F(BaselineTest, CreateGetReplaceAndNames) {
  const auto id = study(true);
  const std::string ref = "s" + std::to_string(id);
  auto made = create_baseline(*store, *baselines, {{"name", "main"}, {"study", ref}, {"description", "first"}});
  ASSERT_TRUE(made) << ccmpd::format_errors(made.errors());
  EXPECT_EQ(made->spec_hashes["demo"], json({"hash0", "hash1"}));
  EXPECT_EQ(made->code_versions, json({"abc123"}));
  auto again = create_baseline(*store, *baselines, {{"name", "main"}, {"study", ref}});
  ASSERT_FALSE(again);
  EXPECT_EQ(again.errors()[0].kind, ccmpd::ErrorKind::resource);
  EXPECT_TRUE(create_baseline(*store, *baselines, {{"name", "main"}, {"study", ref}, {"replace", true}}));
  auto got = baselines->get("main");
  ASSERT_TRUE(got);
  EXPECT_EQ(got->snapshot["studies"][0]["points"].size(), 2u);
  EXPECT_EQ(baselines->list().size(), 1u);

  auto bad = create_baseline(*store, *baselines, {{"name", "s12"}, {"study", "nope"}, {"extra", 1}});
  ASSERT_FALSE(bad);
  std::set<std::string> pointers;
  for (const auto& e : bad.errors()) pointers.insert(e.pointer);
  EXPECT_EQ(pointers, (std::set<std::string>{"/name", "/study", "/extra"}));
  EXPECT_TRUE(valid_baseline_name("nightly-main_1.2"));
  EXPECT_FALSE(valid_baseline_name("a/b"));
}

TEST_F(BaselineTest, TheBaselineIsFrozenAndComparisonsAreStored) {
  const auto id = study(true);
  ASSERT_TRUE(create_baseline(*store, *baselines, {{"name", "main"}, {"study", "s" + std::to_string(id)}}));
  auto base = resolve_side(*store, *baselines, "main", true);
  auto cand = resolve_side(*store, *baselines, "s" + std::to_string(id), false);
  ASSERT_TRUE(base);
  ASSERT_TRUE(cand);
  const json cmp = compare_snapshots(base->snapshot, cand->snapshot, Tolerances{});
  EXPECT_EQ(cmp["verdict"], "pass");
  auto row = baselines->add_comparison("main", cmp);
  ASSERT_TRUE(row);
  EXPECT_EQ(row->doc["id"], "c" + std::to_string(row->id));
  auto back = baselines->comparison(row->id);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->verdict, "pass");
  EXPECT_EQ(back->doc["counts"], cmp["counts"]);
  // An unknown ref on either side is an error naming it.
  EXPECT_FALSE(resolve_side(*store, *baselines, "nosuch", true));
  EXPECT_FALSE(resolve_side(*store, *baselines, "s999", false));
}
