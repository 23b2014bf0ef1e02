// Unit tier: the resource guard refuses a run that cannot fit, before allocating anything.
#include "spec/resources.hpp"
#include "test_support.hpp"

using namespace ccmpd;

TEST(ResourceGuard, RefusesAGridLargerThanTheMachineUpFront) {
  auto doc = ccmpd::testing::load_json("jobs/bar1d/case_e.json");
  doc.erase("horizon");
  doc["m"] = 3;
  doc["grid"]["dx"] = 1e-9;  // 3e10 nodes: about 1.7 TB
  doc["pd_region"] = {{"min", {10.0}}, {"max", {20.0}}};
  const Spec spec = ccmpd::testing::parse_or_fail(doc);
  EXPECT_NEAR(grid_nodes(spec), 3e10 + 1, 1e3);
  const auto refused = check_resources(spec, generic_memory_bytes(spec), Resources{24e9});
  ASSERT_EQ(refused.size(), 1u);
  EXPECT_EQ(refused[0].kind, ErrorKind::resource);
  EXPECT_EQ(refused[0].pointer, "/grid/dx");
  EXPECT_NE(refused[0].reason.find("GB"), std::string::npos);
  // Through the entry point, on this machine: refused, not attempted.
  NullProgress progress;
  auto result = run(spec, progress);
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.errors().front().kind, ErrorKind::resource);
}

TEST(ResourceGuard, AcceptsThePaperCase) {
  const Spec spec = ccmpd::testing::parse_or_fail(ccmpd::testing::load_json("jobs/bar1d/case_e.json"));
  EXPECT_DOUBLE_EQ(grid_nodes(spec), 31.0);
  EXPECT_TRUE(check_resources(spec, generic_memory_bytes(spec), Resources{1e9}).empty());
  EXPECT_FALSE(check_resources(spec, 2e9, Resources{1e9}).empty());
}
