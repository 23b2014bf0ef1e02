// Verification tier: patch tests of the 1D coupled bar (no ghost forces under linear fields).
#include <cmath>

#include "test_support.hpp"

using namespace ccmpd;

namespace {

Result run_field(const std::string& u, double dx, double m, double alpha, double lo, double hi) {
  nlohmann::json doc = {{"scene", "bar1d"},
                        {"grid", {{"length", 30.0}, {"dx", dx}}},
                        {"m", m},
                        {"pd_region", {{"min", {lo}}, {"max", {hi}}}},
                        {"material", {{"E", 3.0}}},
                        {"pd_model", {{"alpha", alpha}}},
                        {"displacement", {{"u", {u}}, {"params", {{"a", 2e-3}, {"b", 0.25}}}}}};
  return ccmpd::testing::run_or_fail(ccmpd::testing::parse_or_fail(doc));
}

}  // namespace

TEST(Bar1dPatch, RigidTranslationGivesNoReactions) {
  for (double m : {1.0, 2.0, 3.0, 4.5, 6.0})
    for (double alpha : {0.0, 1.0, 2.0}) {
      const Result r = run_field("b", 0.5, m, alpha, 9.0, 21.0);
      for (double F : r.reactions) EXPECT_LE(std::fabs(F), 1e-14 * 3.0 / 0.5 * 0.25) << "m " << m << " alpha " << alpha;
    }
}

TEST(Bar1dPatch, UniformStrainLoadsOnlyTheBarEnds) {
  // The paper's bar (L = 30, dx = 1); "away from the ends" reactions below 1e-14 of the largest.
  for (double m : {1.0, 2.0, 3.0, 5.0, 8.0})
    for (double alpha : {0.0, 1.0, 2.0})
      for (double lo : {9.0, 10.0}) {
        const Result r = run_field("a*x", 1.0, m, alpha, lo, lo + 10.0);
        const std::size_t n = r.reactions.size();
        double largest = 0.0;
        for (double F : r.reactions) largest = std::fmax(largest, std::fabs(F));
        // The ends carry the traction E a: -E a at x = 0 and +E a at x = L.
        EXPECT_NEAR(r.reactions.front(), -3.0 * 2e-3, 1e-16);
        EXPECT_NEAR(r.reactions.back(), 3.0 * 2e-3, 1e-16);
        for (std::size_t i = 1; i + 1 < n; ++i)
          EXPECT_LE(std::fabs(r.reactions[i]), 1e-14 * largest) << "node " << i << " m " << m << " alpha " << alpha;
        EXPECT_LT(r.e_r[0], 1e-13);
      }
}

TEST(Bar1dPatch, UniformStrainPlusTranslationOnFineGrids) {
  // Finer grids and an offset: the rounding floor is (L/dx) eps relative, so 1e-12 here.
  for (double m : {2.0, 4.0, 8.0}) {
    const Result r = run_field("a*x + b", 0.25, m, 1.0, 9.0, 19.0);
    for (std::size_t i = 1; i + 1 < r.reactions.size(); ++i) EXPECT_LE(std::fabs(r.reactions[i]), 1e-12 * 6e-3);
    EXPECT_LT(r.e_r[0], 1e-12);
  }
}

TEST(Bar1dPatch, QuadraticAndCubicFieldsAreBalancedWhenTheCubicSpansTheBar) {
  // Remark 2: a cubic over the whole bar gives F = 0 (u''' equal at both interfaces).
  const Result r = run_field("a*x^3/27 + b", 1.0, 3.0, 1.0, 10.0, 20.0);
  EXPECT_LT(r.e_r[0], 1e-12);
  ASSERT_EQ(r.interfaces.size(), 2u);
  EXPECT_LT(std::fabs((*r.F_analytical)[0]), 1e-7 * std::fabs(*r.interfaces[0].F_analytical));
}

TEST(Bar1dConvergence, OutOfBalanceFallsAsDeltaSquared) {
  // (38): at fixed m, sum F scales with delta^2; the fitted log-log slope is 2.
  auto doc = ccmpd::testing::load_json("jobs/bar1d/case_e.json");
  std::vector<double> deltas = {3.0, 1.5, 0.75, 0.375}, sums;
  for (double d : deltas) {
    doc.erase("horizon");
    doc["m"] = 3;
    doc["grid"]["dx"] = d / 3.0;
    sums.push_back(std::fabs(ccmpd::testing::run_or_fail(ccmpd::testing::parse_or_fail(doc)).sum_F[0]));
  }
  for (std::size_t k = 1; k < deltas.size(); ++k) {
    const double slope = std::log(sums[k - 1] / sums[k]) / std::log(deltas[k - 1] / deltas[k]);
    EXPECT_NEAR(slope, 2.0, 1e-6);
  }
}
