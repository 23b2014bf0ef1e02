// Regression tier for plate2d: the paper's 2D tables (section 4.2, appendix B.2.1) to their printed
// digits; machine-epsilon entries as < 1e-13.
#include <cmath>

#include "scenes/plate2d.hpp"
#include "test_support.hpp"

using namespace ccmpd;
using ccmpd::testing::run_job;

namespace {

const InterfaceReport& side(const Result& r, const std::string& name) {
  for (const auto& itf : r.interfaces)
    if (itf.extra["side"] == name) return itf;
  throw std::runtime_error("no interface " + name);
}

}  // namespace

TEST(Plate2dTableB14, NonlocalTractionsLinearAndQuadratic) {
  const double E = 1.0, delta = 0.75, alpha = 3.0, x0 = 11.5, y0 = 24.125;
  auto linear = [](double, double y) { return std::array<double, 2>{0.0, 0.5 * (y - 12.75) / (15.0 - 12.75)}; };
  auto quadratic = [](double x, double y) {
    return std::array<double, 2>{0.0, (-(x - 11.5) * (x - 11.5) - (y - 23.0) * (y - 23.0) + 2.25 * 2.25) / (15.0 * 15.0)};
  };
  const double K = plate2d::traction_discrepancy_2d(E, alpha);
  // Analytical (B.30b) at x0: t_2 = 9E/8 du2/dy (B.29b), plus K delta u2,xx for the quadratic.
  const double t2_lin = 9.0 / 8.0 * 0.5 / 2.25, t2_quad = 9.0 / 8.0 * (-2.0 * (y0 - 23.0) / 225.0);
  const double tau2_quad = t2_quad + K * delta * (-2.0 / 225.0);
  EXPECT_PRINTS_AS(t2_lin, 2.50e-01, 3);
  EXPECT_PRINTS_AS(t2_quad, -1.12e-02, 3);
  EXPECT_PRINTS_AS(tau2_quad, -1.19e-02, 3);
  struct Row { int m; bool quad; double tau1; double tau2_num; double err; };
  const Row rows[] = {
      {3, false, -5.83e-19, 2.56e-01, 5.50e-03}, {8, false, -4.86e-18, 2.51e-01, 6.33e-04},
      {3, true, 2.62e-19, -1.22e-02, 2.69e-04}, {8, true, -4.40e-17, -1.19e-02, 3.18e-05},
  };
  for (const auto& row : rows) {
    const auto tau = plate2d::tau_num_b38(E, delta, delta / row.m, alpha,
                                          row.quad ? std::function<std::array<double, 2>(double, double)>(quadratic) : linear, x0, y0);
    EXPECT_LT(std::fabs(tau[0]), 1e-13) << "m = " << row.m;  // printed as ~1e-18: rounding
    EXPECT_PRINTS_AS(tau[1], row.tau2_num, 3) << "m = " << row.m;
    EXPECT_PRINTS_AS(std::fabs(tau[1] - (row.quad ? tau2_quad : t2_lin)), row.err, 3) << "m = " << row.m;
  }
}

TEST(Plate2dTableB14, VerticalInterfaceSwapsTheComponents) {
  // The fields of table B.13 on u1, varying in x, across a vertical interface (Fig. B.28b): the
  // x-component carries the traction, the y-component is rounding.
  const double E = 1.0, delta = 0.75, alpha = 3.0;
  auto lin_h = [](double, double y) { return std::array<double, 2>{0.0, 0.5 * (y - 12.75) / 2.25}; };
  auto lin_v = [](double x, double) { return std::array<double, 2>{0.5 * (x - 12.75) / 2.25, 0.0}; };
  auto quad_h = [](double x, double y) { return std::array<double, 2>{0.0, (-(x - 11.5) * (x - 11.5) - (y - 23.0) * (y - 23.0) + 2.25 * 2.25) / 225.0}; };
  auto quad_v = [](double x, double y) { return std::array<double, 2>{(-(y - 11.5) * (y - 11.5) - (x - 23.0) * (x - 23.0) + 2.25 * 2.25) / 225.0, 0.0}; };
  for (int m : {3, 8}) {
    const double dx = delta / m;
    const auto h1 = plate2d::tau_num_b38(E, delta, dx, alpha, lin_h, 11.5, 24.125);
    const auto v1 = plate2d::tau_num_b38(E, delta, dx, alpha, lin_v, 24.125, 11.5, 0);
    const auto h2 = plate2d::tau_num_b38(E, delta, dx, alpha, quad_h, 11.5, 24.125);
    const auto v2 = plate2d::tau_num_b38(E, delta, dx, alpha, quad_v, 24.125, 11.5, 0);
    EXPECT_NEAR(v1[0], h1[1], 1e-14) << "m = " << m;
    EXPECT_NEAR(v2[0], h2[1], 1e-14) << "m = " << m;
    EXPECT_LT(std::fabs(v1[1]), 1e-13);
    EXPECT_LT(std::fabs(v2[1]), 1e-13);
  }
}

TEST(Plate2dTable6, CaseIBilinearOverAStraightInterface) {
  const Result r = run_job("jobs/plate2d/case_I.json");
  EXPECT_EQ(r.nodes, 97u * 137u);
  EXPECT_EQ(r.pd_nodes, 41u * 41u);
  EXPECT_NEAR(*r.gamma, 0.97847103415, 5e-11);  // printed truncated: 0.9784710341
  EXPECT_LT(r.e_r[0], 1e-13);  // printed 3.28e-16
  EXPECT_LT(r.e_r[1], 1e-13);  // printed 5.64e-17
  EXPECT_GT(r.sum_abs_F[1], 1e-3);
}

TEST(Plate2dTable6, CaseIVerticalVariantSwapsTheComponents) {
  const Result r = run_job("jobs/plate2d/case_I_vertical.json");
  EXPECT_LT(r.e_r[0], 1e-13);
  EXPECT_LT(r.e_r[1], 1e-13);
  EXPECT_GT(r.sum_abs_F[0], 1e-3);
}

TEST(Plate2dTable8, CaseIIQuadraticOverAStraightInterface) {
  const Result r = run_job("jobs/plate2d/case_II.json");
  EXPECT_LT(r.e_r[0], 1e-13);  // printed 1.40e-16
  EXPECT_PRINTS_AS(r.e_r[1], 5.00e-04, 3);
  // The imbalance sits on the lower side, where the field crosses Gamma.
  const auto& bottom = side(r, "bottom");
  EXPECT_NEAR(bottom.extra["out_of_balance"][1].get<double>(), r.sum_F[1], 1e-12);
  // (74), smooth part: F_2 = -K delta integral of u2,xx = -K delta (-2/q^2) (chord of Q on Gamma).
  const double chord = 2 * std::sqrt(2.25 * 2.25 - (15.0 - 13.875) * (15.0 - 13.875));
  const double expected = -plate2d::traction_discrepancy_2d(1.0, 3.0) * 0.75 * (-2.0 / 225.0) * chord;
  EXPECT_NEAR(bottom.extra["F_analytical"][1].get<double>(), expected, 2e-3 * std::fabs(expected));
  // F_1 vanishes: only finite-difference rounding (step 6e-5) remains.
  EXPECT_NEAR(bottom.extra["F_analytical"][0].get<double>(), 0.0, 1e-8 * std::fabs(expected));
  // With the kinks on the circle included, the leading term integrates to zero along Gamma.
  EXPECT_NEAR(bottom.extra["F_analytical_distributional"][1].get<double>(), 0.0, 1e-9);
}

TEST(Plate2dTable8, CaseIIVerticalVariantSwapsTheComponents) {
  const Result h = run_job("jobs/plate2d/case_II.json");
  const Result v = run_job("jobs/plate2d/case_II_vertical.json");
  EXPECT_LT(v.e_r[1], 1e-13);
  EXPECT_PRINTS_AS(v.e_r[0], 5.00e-04, 3);
  // The vertical job is case II mirrored about the line x - y = -6: same imbalance, other component.
  EXPECT_NEAR(v.sum_F[0], h.sum_F[1], 1e-12);
}

TEST(Plate2dTable10, CaseIIIBilinearOverACorner) {
  const Result r = run_job("jobs/plate2d/case_III.json");
  EXPECT_PRINTS_AS(r.e_r[0], 4.31e-03, 3);
  EXPECT_LT(r.e_r[1], 1e-13);  // printed 3.09e-16
  // The corner bucket of the per-node map carries a share of sum F_x.
  double corner_x = 0;
  for (const auto& c : r.extra["corners"])
    if (c["corner"] == "lower_right") corner_x = c["out_of_balance"][0].get<double>();
  EXPECT_GT(std::fabs(corner_x), 1e-3);
}

TEST(Plate2dTable9, DeltaConvergenceWithM8) {
  // Printed: e_ry 1.86e-3, 7.23e-4, 1.60e-4 and sum F_2/delta -8.08e-4, -7.05e-4, -3.33e-4. With
  // nodes at (i dx, j dx) from the plate corner delta = 0.375 reproduces them to ~1 %; the other two
  // grids sit differently relative to the field (docs/plate2d.md).
  const char* jobs[] = {"jobs/plate2d/case_II_m8_delta_0p75.json", "jobs/plate2d/case_II_m8_delta_0p375.json",
                        "jobs/plate2d/case_II_m8_delta_0p1875.json"};
  double prev_e = 1.0, prev_s = 1.0;
  for (const char* job : jobs) {
    const Result r = run_job(job);
    EXPECT_NEAR(*r.gamma, 0.99747625995, 5e-11) << job;  // printed truncated: 0.9974762599
    EXPECT_LT(r.e_r[0], 1e-13) << job;
    EXPECT_LT(r.e_r[1], prev_e) << job;
    const double s = r.sum_F[1] / r.horizon;
    EXPECT_LT(s, 0.0) << job;
    EXPECT_LT(std::fabs(s), prev_s) << job;
    prev_e = r.e_r[1];
    prev_s = std::fabs(s);
    if (std::fabs(r.horizon - 0.375) < 1e-12) {
      EXPECT_NEAR(r.e_r[1], 7.23e-04, 0.015 * 7.23e-04);
      EXPECT_NEAR(s, -7.05e-04, 0.015 * 7.05e-04);
    }
  }
}
