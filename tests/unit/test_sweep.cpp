// Study expansion: product and zip, errors naming the study's own JSON Pointers, and the paper's
// studies in jobs/studies/ expanding to the cases of jobs/bar1d/.
#include <gtest/gtest.h>

#include <set>

#include "core/json_pointer.hpp"
#include "service/test_support.hpp"
#include "scenes/run.hpp"
#include "spec/spec.hpp"
#include "store/clock.hpp"
#include "store/store.hpp"
#include "studies/sweep.hpp"

using namespace ccmpd::server;
using nlohmann::json;

namespace {

json case_e() {
  json s = ccmpd::test::read_json(ccmpd::test::source_path("jobs/bar1d/case_e.json"));
  s.erase("name");
  s.erase("description");
  return s;
}

bool names(const std::vector<ccmpd::Error>& errors, const std::string& pointer) {
  for (const auto& e : errors)
    if (e.pointer == pointer) return true;
  return false;
}

}  // namespace

TEST(Sweep, EscapesPointerTokens) {
  EXPECT_EQ(ccmpd::escape_pointer_token("/grid/dx"), "~1grid~1dx");
  EXPECT_EQ(ccmpd::escape_pointer_token("a~b"), "a~0b");
}

TEST(Sweep, ProductVariesTheLastKeyFastest) {
  json study = {{"base", case_e()}, {"mode", "product"},
                {"sweep", {{"/displacement/params/X1", {16, 17}}, {"/displacement/params/X2", {23, 24, 25}}}}};
  auto points = expand_sweep(study);
  ASSERT_TRUE(points.ok());
  ASSERT_EQ(points->size(), 6u);
  EXPECT_EQ((*points)[0].values["/displacement/params/X1"], 16);
  EXPECT_EQ((*points)[0].values["/displacement/params/X2"], 23);
  EXPECT_EQ((*points)[1].values["/displacement/params/X2"], 24);
  EXPECT_EQ((*points)[3].values["/displacement/params/X1"], 17);
  EXPECT_EQ((*points)[3].values["/displacement/params/X2"], 23);
  EXPECT_EQ((*points)[5].spec["displacement"]["params"]["X2"], 25);
  EXPECT_EQ((*points)[5].spec["displacement"]["params"]["a"], 0.0001);  // the rest of base is kept
}

TEST(Sweep, ZipPairsValuesByIndex) {
  json study = {{"base", case_e()}, {"mode", "zip"}, {"sweep", {{"/grid/dx", {1.0, 0.5}}, {"/horizon", {3, 1.5}}}}};
  auto points = expand_sweep(study);
  ASSERT_TRUE(points.ok());
  ASSERT_EQ(points->size(), 2u);
  EXPECT_EQ((*points)[1].spec["grid"]["dx"], 0.5);
  EXPECT_EQ((*points)[1].spec["horizon"], 1.5);
}

TEST(Sweep, ZipWithUnequalLengthsNamesTheSweepKey) {
  json study = {{"base", case_e()}, {"mode", "zip"},
                {"sweep", {{"/displacement/params/X1", {1, 2, 3}}, {"/displacement/params/X2", {4, 5}}}}};
  auto points = expand_sweep(study);
  ASSERT_FALSE(points.ok());
  EXPECT_TRUE(names(points.errors(), "/sweep/~1displacement~1params~1X2")) << ccmpd::format_errors(points.errors());
  EXPECT_NE(points.errors()[0].reason.find("equal length"), std::string::npos);
}

TEST(Sweep, StructureErrorsNameTheirKeys) {
  auto bad_mode = expand_sweep({{"base", case_e()}, {"mode", "diagonal"}, {"sweep", json::object()}});
  ASSERT_FALSE(bad_mode.ok());
  EXPECT_TRUE(names(bad_mode.errors(), "/mode"));
  auto no_base = expand_sweep({{"sweep", json::object()}});
  ASSERT_FALSE(no_base.ok());
  EXPECT_TRUE(names(no_base.errors(), "/base"));
  auto not_pointer = expand_sweep({{"base", case_e()}, {"sweep", {{"grid/dx", {1}}}}});
  ASSERT_FALSE(not_pointer.ok());
  EXPECT_TRUE(names(not_pointer.errors(), "/sweep/grid~1dx"));
  auto empty_list = expand_sweep({{"base", case_e()}, {"sweep", {{"/grid/dx", json::array()}}}});
  ASSERT_FALSE(empty_list.ok());
  EXPECT_TRUE(names(empty_list.errors(), "/sweep/~1grid~1dx"));
  auto unknown = expand_sweep({{"base", case_e()}, {"sweep", json::object()}, {"extra", 1}});
  ASSERT_FALSE(unknown.ok());
  EXPECT_TRUE(names(unknown.errors(), "/extra"));
  auto too_many = expand_sweep({{"base", case_e()}, {"sweep", {{"/a", json::array({1, 2, 3, 4})}, {"/b", json::array({1, 2, 3})}}}}, 10);
  ASSERT_FALSE(too_many.ok());
  EXPECT_TRUE(names(too_many.errors(), "/sweep"));
}

TEST(Sweep, NullRemovesTheKey) {
  json study = {{"base", case_e()}, {"mode", "zip"}, {"sweep", {{"/horizon", {nullptr}}, {"/m", {3}}}}};
  auto points = expand_sweep(study);
  ASSERT_TRUE(points.ok());
  EXPECT_FALSE((*points)[0].spec.contains("horizon"));
  EXPECT_EQ((*points)[0].spec["m"], 3);
  EXPECT_TRUE(prepare_study(study).ok());
}

TEST(Sweep, InvalidPointValueNamesTheSweptValue) {
  json study = {{"base", case_e()}, {"mode", "product"}, {"sweep", {{"/grid/dx", {1.0, -0.5}}}}};
  auto prepared = prepare_study(study);
  ASSERT_FALSE(prepared.ok());
  EXPECT_TRUE(names(prepared.errors(), "/sweep/~1grid~1dx/1")) << ccmpd::format_errors(prepared.errors());
}

TEST(Sweep, InvalidBaseNamesTheBaseKey) {
  json base = case_e();
  base["grid"].erase("dx");
  json study = {{"base", base}, {"sweep", {{"/horizon", {3, 2}}}}};
  auto prepared = prepare_study(study);
  ASSERT_FALSE(prepared.ok());
  EXPECT_TRUE(names(prepared.errors(), "/base/grid/dx")) << ccmpd::format_errors(prepared.errors());
  EXPECT_EQ(prepared.errors().size(), 1u);  // reported once, not once per point
}

TEST(Sweep, HorizonAndMBothGivenIsAnError) {
  json study = {{"base", case_e()}, {"sweep", {{"/m", {3}}}}};  // base has horizon
  auto prepared = prepare_study(study);
  ASSERT_FALSE(prepared.ok());
}

TEST(Sweep, StudyHashDependsOnThePoints) {
  json a = {{"base", case_e()}, {"mode", "zip"}, {"sweep", {{"/grid/dx", {1.0, 0.5}}, {"/horizon", {3, 1.5}}}}};
  json b = a;
  b["sweep"]["/horizon"] = {3, 1.0};
  json c = a;
  c["name"] = "same points, other name";
  auto pa = prepare_study(a), pb = prepare_study(b), pc = prepare_study(c);
  ASSERT_TRUE(pa.ok() && pb.ok() && pc.ok());
  EXPECT_NE(pa->hash, pb->hash);
  EXPECT_EQ(pa->hash, pc->hash);
  EXPECT_NE(pa->points[0].job->spec_hash, pa->points[1].job->spec_hash);
}

TEST(PaperStudies, Table2IsCasesAToE) {
  const json study = ccmpd::test::read_json(ccmpd::test::source_path("jobs/studies/table2.json"));
  auto prepared = prepare_study(study);
  ASSERT_TRUE(prepared.ok()) << ccmpd::format_errors(prepared.errors());
  const char* cases[] = {"a", "b", "c", "d", "e"};
  ASSERT_EQ(prepared->points.size(), 5u);
  for (int i = 0; i < 5; ++i) {
    json c = ccmpd::test::read_json(ccmpd::test::source_path(std::string("jobs/bar1d/case_") + cases[i] + ".json"));
    c.erase("name");
    c.erase("description");
    auto job = prepare_job(c);
    ASSERT_TRUE(job.ok());
    EXPECT_EQ(prepared->points[i].job->spec_hash, job->spec_hash) << "case " << cases[i];
  }
}

TEST(PaperStudies, Table3IsCasesEToI) {
  const json study = ccmpd::test::read_json(ccmpd::test::source_path("jobs/studies/table3.json"));
  auto points = expand_sweep(study);
  ASSERT_TRUE(points.ok());
  const char* cases[] = {"e", "f", "g", "h", "i"};
  ASSERT_EQ(points->size(), 5u);
  for (int i = 0; i < 5; ++i) {
    auto point = ccmpd::parse_spec((*points)[i].spec);
    auto reference = ccmpd::parse_spec(ccmpd::test::read_json(ccmpd::test::source_path(std::string("jobs/bar1d/case_") + cases[i] + ".json")));
    ASSERT_TRUE(point.ok() && reference.ok()) << "case " << cases[i];
    EXPECT_DOUBLE_EQ(point->dx, reference->dx) << "case " << cases[i];
    EXPECT_NEAR(point->horizon, reference->horizon, 1e-12) << "case " << cases[i];
    EXPECT_NEAR(point->m, reference->m, 1e-9) << "case " << cases[i];
    EXPECT_EQ(point->displacement.params, reference->displacement.params);
    EXPECT_EQ(point->pd_min, reference->pd_min);
  }
}

TEST(PaperStudies, Table9IsTheM8PlateCases) {
  const json study = ccmpd::test::read_json(ccmpd::test::source_path("jobs/studies/table9.json"));
  auto points = expand_sweep(study);
  ASSERT_TRUE(points.ok());
  const char* cases[] = {"0p75", "0p375", "0p1875"};
  ASSERT_EQ(points->size(), 3u);
  for (int i = 0; i < 3; ++i) {
    json c = ccmpd::test::read_json(ccmpd::test::source_path(std::string("jobs/plate2d/case_II_m8_delta_") + cases[i] + ".json"));
    c.erase("name");
    c.erase("description");
    EXPECT_EQ((*points)[i].spec, c) << cases[i];
  }
}

TEST(Sweep, AnIndexPastTheEndOfAnArrayIsRefusedNotPadded) {
  // 480 bytes that asked for a million nulls in every point (hostile_requests found it).
  for (const char* key : {"/pd_region/min/1000000", "/pd_region/min/99999999999", "/pd_region/min/2", "/new/5"}) {
    auto out = expand_sweep(json{{"base", case_e()}, {"sweep", {{key, {1}}}}}, 100);
    ASSERT_FALSE(out) << key;
    EXPECT_NE(out.errors()[0].reason.find("array index"), std::string::npos) << key << ": " << out.errors()[0].reason;
  }
  // Replacing an element, appending at the end (index = size or "-") and a new key still work.
  for (const char* key : {"/pd_region/min/0", "/pd_region/min/1", "/pd_region/min/-", "/new/0", "/displacement/params/b"}) {
    auto out = expand_sweep(json{{"base", case_e()}, {"sweep", {{key, {7}}}}}, 100);
    ASSERT_TRUE(out) << key << ": " << ccmpd::format_errors(out.errors());
  }
  auto appended = expand_sweep(json{{"base", case_e()}, {"sweep", {{"/pd_region/min/1", {7}}}}}, 100);
  ASSERT_TRUE(appended);
  EXPECT_EQ((*appended)[0].spec["pd_region"]["min"], json::array({10, 7}));
}

TEST(SwitchingStudy, SweepsTheSchemeAndItsTargetsInOneZip) {
  const json study = ccmpd::test::read_json(ccmpd::test::source_path("jobs/studies/three_point_bending_switching.json"));
  auto points = expand_sweep(study);
  ASSERT_TRUE(points.ok()) << format_errors(points.errors());
  const auto& scheme = study["sweep"]["/switching/scheme"];
  ASSERT_EQ(points->size(), scheme.size());
  for (std::size_t i = 0; i < points->size(); ++i) {
    const json& sw = (*points)[i].spec["switching"];
    EXPECT_EQ(sw["scheme"], scheme[i]);
    // A null in the sweep removes the key: each point carries only what its scheme reads.
    EXPECT_EQ(sw.contains("e_r_target"), sw["scheme"] == "e_r") << sw.dump();
    EXPECT_EQ(sw.contains("d2_threshold"), sw["scheme"] == "d2") << sw.dump();
    EXPECT_EQ((*points)[i].indices["/switching/scheme"], i);
  }
  auto prepared = prepare_study(study);
  ASSERT_TRUE(prepared.ok()) << format_errors(prepared.errors());
  std::set<std::string> hashes;
  for (const auto& p : prepared->points) hashes.insert(p.job->spec_hash);
  EXPECT_EQ(hashes.size(), scheme.size());  // one job per point: no two points are the same spec
}

TEST(SwitchingStudy, AnInvalidPointNamesItsOwnIndexWhereAValueRepeats) {
  // The target is null (removed) at points 0 and 2; point 2 is an "e_r" run without a target.
  json study = ccmpd::test::read_json(ccmpd::test::source_path("jobs/studies/three_point_bending_switching.json"));
  study["sweep"] = {{"/switching/scheme", {"scheme1", "e_r", "e_r"}}, {"/switching/e_r_target", {nullptr, 1e-2, nullptr}}};
  auto prepared = prepare_study(study);
  ASSERT_FALSE(prepared.ok());
  EXPECT_TRUE(names(prepared.errors(), "/sweep/~1switching~1e_r_target/2")) << format_errors(prepared.errors());
  EXPECT_FALSE(names(prepared.errors(), "/sweep/~1switching~1e_r_target/0")) << format_errors(prepared.errors());
}

TEST(Sweep, PointsOfEqualValuesShareOneCheckedJob) {
  // Five points, two distinct specs: each is checked once and its points share the one job; the
  // store makes one job per spec (force: one per point, as before).
  const json study = {{"base", case_e()}, {"mode", "zip"}, {"sweep", {{"/grid/dx", {1.0, 0.5, 1.0, 1.0, 0.5}}}}};
  auto prepared = prepare_study(study);
  ASSERT_TRUE(prepared.ok()) << format_errors(prepared.errors());
  const auto& p = prepared->points;
  ASSERT_EQ(p.size(), 5u);
  EXPECT_EQ(p[0].job.get(), p[2].job.get());
  EXPECT_EQ(p[0].job.get(), p[3].job.get());
  EXPECT_EQ(p[1].job.get(), p[4].job.get());
  EXPECT_NE(p[0].job.get(), p[1].job.get());
  // Each job is the one a single check of that point's spec gives.
  auto expanded = expand_sweep(study);
  ASSERT_TRUE(expanded.ok());
  for (std::size_t i = 0; i < p.size(); ++i) {
    auto single = prepare_job((*expanded)[i].spec);
    ASSERT_TRUE(single.ok());
    EXPECT_EQ(p[i].job->spec_hash, single->spec_hash) << i;
    EXPECT_EQ(p[i].job->spec, single->spec) << i;
    EXPECT_EQ(p[i].values, (*expanded)[i].values) << i;
    EXPECT_EQ(p[i].job->spec["grid"]["dx"], study["sweep"]["/grid/dx"][i]) << i;
  }

  ccmpd::test::TempDir dir;
  FakeClock clock;
  auto store = Store::open(dir / "db.sqlite", clock);
  ASSERT_TRUE(store.ok());
  const auto first = (*store)->submit_study(prepared->hash, study, prepared->mode, p, false);
  EXPECT_EQ(first.points, 5);
  EXPECT_EQ((*store)->spec_storage().jobs, 2);
  const auto rows = (*store)->study_points(first.id);
  ASSERT_EQ(rows.size(), 5u);
  EXPECT_EQ(rows[0].job.id, rows[2].job.id);
  EXPECT_EQ(rows[0].job.id, rows[3].job.id);
  EXPECT_EQ(rows[1].job.id, rows[4].job.id);
  EXPECT_NE(rows[0].job.id, rows[1].job.id);
  const auto forced = (*store)->submit_study(prepared->hash, study, prepared->mode, p, true);
  EXPECT_EQ((*store)->spec_storage().jobs, 2 + 5);
  std::set<std::int64_t> forced_jobs;
  for (const auto& row : (*store)->study_points(forced.id)) forced_jobs.insert(row.job.id);
  EXPECT_EQ(forced_jobs.size(), 5u);
}

TEST(Sweep, AValueThatCannotBeWrittenIsNamedAtEachOfItsIndices) {
  // /horizon is a number: nothing can be written below it. Points 0 and 2 have the same value;
  // each is named at its own index, as expand_sweep names them.
  const json study = {{"base", case_e()}, {"mode", "zip"}, {"sweep", {{"/horizon/x", {1, 2, 1}}}}};
  auto prepared = prepare_study(study);
  ASSERT_FALSE(prepared.ok());
  auto expanded = expand_sweep(study);
  ASSERT_FALSE(expanded.ok());
  std::vector<std::string> pointers, expanded_pointers;
  for (const auto& e : prepared.errors()) pointers.push_back(e.pointer);
  for (const auto& e : expanded.errors()) expanded_pointers.push_back(e.pointer);
  EXPECT_EQ(pointers, (std::vector<std::string>{"/sweep/~1horizon~1x/0", "/sweep/~1horizon~1x/1", "/sweep/~1horizon~1x/2"}))
      << format_errors(prepared.errors());
  EXPECT_EQ(pointers, expanded_pointers);
  EXPECT_NE(prepared.errors()[2].reason.find("cannot write this value into the base spec"), std::string::npos);
}
