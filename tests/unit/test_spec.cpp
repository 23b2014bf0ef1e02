// Unit tier: spec checks at the boundary (schema, then semantics), defaults, hashing.
#include "spec/sections.hpp"
#include "test_support.hpp"

using namespace ccmpd;

namespace {

nlohmann::json case_e() { return ccmpd::testing::load_json("jobs/bar1d/case_e.json"); }

std::string first_pointer(const nlohmann::json& doc) {
  auto spec = parse_spec(doc);
  EXPECT_FALSE(spec.ok());
  return spec.ok() ? std::string("<accepted>") : spec.errors().front().pointer;
}

}  // namespace

TEST(Spec, AcceptsThePaperCaseAndFillsDefaults) {
  auto doc = case_e();
  doc["pd_model"].erase("alpha");
  const Spec spec = ccmpd::testing::parse_or_fail(doc);
  EXPECT_EQ(spec.dim, 1);
  EXPECT_DOUBLE_EQ(spec.horizon, 3.0);
  EXPECT_DOUBLE_EQ(spec.m, 3.0);
  EXPECT_DOUBLE_EQ(spec.pd_model.alpha, 1.0);
  EXPECT_DOUBLE_EQ(spec.doc["pd_model"]["alpha"].get<double>(), 1.0);
}

TEST(Spec, HorizonOrMButNotBoth) {
  auto both = case_e();
  both["m"] = 3;
  EXPECT_EQ(first_pointer(both), "/m");
  auto neither = case_e();
  neither.erase("horizon");
  EXPECT_EQ(first_pointer(neither), "/horizon");
  auto small = case_e();
  small["horizon"] = 0.5;
  EXPECT_EQ(first_pointer(small), "/horizon");
}

TEST(Spec, SchemaErrorsNameTheKey) {
  auto doc = case_e();
  doc["grid"]["dx"] = -1;
  EXPECT_EQ(first_pointer(doc), "/grid/dx");
  doc = case_e();
  doc["grid"].erase("dx");
  EXPECT_EQ(first_pointer(doc), "/grid/dx");
  doc = case_e();
  doc["scene"] = "plate3d";
  EXPECT_EQ(first_pointer(doc), "/scene");
  doc = case_e();
  doc["material"]["E"] = "one";
  EXPECT_EQ(first_pointer(doc), "/material/E");
  doc = case_e();
  doc["displacement"]["params"]["a"] = "x";
  EXPECT_EQ(first_pointer(doc), "/displacement/params/a");
}

TEST(Spec, RegionRulesOfSection31) {
  auto doc = case_e();
  doc["pd_region"]["min"] = {1.0};
  EXPECT_EQ(first_pointer(doc), "/pd_region/min/0");
  doc = case_e();
  doc["pd_region"]["max"] = {31.0};
  EXPECT_EQ(first_pointer(doc), "/pd_region/max/0");
  doc = case_e();
  doc["pd_region"] = {{"min", {10.0}}, {"max", {11.0}}};
  EXPECT_EQ(first_pointer(doc), "/pd_region");
}

TEST(Spec, EqualSpecsHashEqual) {
  auto a = case_e();
  auto b = case_e();
  b["horizon"] = 3.0;  // 3 and 3.0 are the same number
  b["pd_model"].erase("alpha");  // the default is filled in
  const Spec sa = ccmpd::testing::parse_or_fail(a), sb = ccmpd::testing::parse_or_fail(b);
  EXPECT_EQ(spec_hash(sa), spec_hash(sb));
  EXPECT_EQ(spec_hash(sa).size(), 64u);
  b["horizon"] = 3.0000001;
  EXPECT_NE(spec_hash(ccmpd::testing::parse_or_fail(b)), spec_hash(sa));
}

TEST(Spec, Sha256KnownAnswer) {
  EXPECT_EQ(sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

// spec section `snapshots`: which load steps keep their node fields in the result file.
TEST(SnapshotSteps, ListedStepsAloneUnlessEveryIsGiven) {
  using ccmpd::snapshot_steps;
  const auto doc = [](const char* text) { return nlohmann::json::parse(text); };
  EXPECT_EQ(snapshot_steps(doc(R"({"snapshots": {"steps": [2, 5]}})"), 8, 10), (std::vector<int>{2, 5, 8}));
  EXPECT_EQ(snapshot_steps(doc(R"({"snapshots": {"steps": [2], "every": 3}})"), 8, 10), (std::vector<int>{2, 3, 6, 8}));
  // No list: every steps/10 (at least 1), and the last.
  EXPECT_EQ(snapshot_steps(doc(R"({})"), 25, 10), (std::vector<int>{2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 25}));
  EXPECT_EQ(snapshot_steps(doc(R"({"snapshots": {"every": 0}})"), 8, 10), (std::vector<int>{8}));
}

// A memo compiles each distinct (expressions, parameters) once and gives the same errors as
// compiling every time: a study's points share their displacement, only dx or m differ.
TEST(Spec, ExpressionCheckMemoCompilesEachDistinctDisplacementOnce) {
  ExpressionCheckMemo memo;
  auto doc = case_e();
  for (double dx : {1.0, 0.5, 0.25}) {
    doc["grid"]["dx"] = dx;
    doc["horizon"] = 3.0;
    EXPECT_TRUE(parse_spec(doc, &memo).ok()) << dx;
  }
  EXPECT_EQ(memo.compiled(), 1u);
  doc["displacement"]["params"]["a"] = 0.0002;  // another parameter value: another compile
  EXPECT_TRUE(parse_spec(doc, &memo).ok());
  EXPECT_EQ(memo.compiled(), 2u);
  auto bad = case_e();
  bad["displacement"]["u"][0] = "x +* a";
  const auto plain = parse_spec(bad), first = parse_spec(bad, &memo), again = parse_spec(bad, &memo);
  ASSERT_FALSE(plain.ok());
  ASSERT_FALSE(first.ok());
  ASSERT_FALSE(again.ok());
  EXPECT_EQ(memo.compiled(), 3u);
  ASSERT_EQ(again.errors().size(), plain.errors().size());
  EXPECT_EQ(again.errors().front().pointer, plain.errors().front().pointer);
  EXPECT_EQ(again.errors().front().reason, plain.errors().front().reason);
  EXPECT_EQ(first.errors().front().reason, plain.errors().front().reason);
}
