// Regression tier: the paper's 1D tables (section 4.1, appendix B.1.1) to their printed digits.
#include <cmath>

#include "scenes/bar1d.hpp"
#include "core/expression.hpp"
#include "test_support.hpp"

using namespace ccmpd;
using ccmpd::testing::run_job;

namespace {

const InterfaceReport& right_interface(const Result& r) {
  for (const auto& itf : r.interfaces)
    if (itf.normal[0] > 0) return itf;
  throw std::runtime_error("no right interface");
}

}  // namespace

TEST(Table2, CubicAwayFromCouplingZonesIsBalanced) {
  for (const char* c : {"a", "b", "c"}) {
    const Result r = run_job(std::string("jobs/bar1d/case_") + c + ".json");
    EXPECT_LT(r.e_r[0], 1e-13) << "case " << c;
    EXPECT_GT(r.sum_abs_F[0], 1e-6) << "case " << c << ": the field must load the bar";
  }
}

TEST(Table2, CubicOverCouplingZones) {
  EXPECT_PRINTS_AS(run_job("jobs/bar1d/case_d.json").e_r[0], 1.98e-03, 3);
  const Result e = run_job("jobs/bar1d/case_e.json");
  EXPECT_PRINTS_AS(e.e_r[0], 5.78e-04, 3);
  // The acceptance figure: 5.7837e-4.
  EXPECT_PRINTS_AS(e.e_r[0], 5.7837e-04, 5);
}

TEST(Table3, MAndDeltaConvergence) {
  struct Row { const char* job; double e_r; double sum_over_delta2; };
  const Row rows[] = {
      {"jobs/bar1d/case_e.json", 5.78e-04, -2.56e-08}, {"jobs/bar1d/case_f.json", 6.33e-04, -2.80e-08},
      {"jobs/bar1d/case_g.json", 6.46e-04, -2.86e-08}, {"jobs/bar1d/case_h.json", 1.45e-04, -2.56e-08},
      {"jobs/bar1d/case_i.json", 1.61e-05, -2.56e-08},
  };
  for (const auto& row : rows) {
    const Result r = run_job(row.job);
    EXPECT_PRINTS_AS(r.e_r[0], row.e_r, 3) << row.job;
    EXPECT_PRINTS_AS(r.sum_F[0] / (r.horizon * r.horizon), row.sum_over_delta2, 3) << row.job;
  }
}

TEST(Table4, SumOfReactionsAgainstAnalyticalAndTractions) {
  struct Row { const char* job; double sum_F; double F; double tau_plus_t; };
  const Row rows[] = {
      {"jobs/bar1d/case_e.json", -2.31e-07, -2.60e-07, 2.31e-07},
      {"jobs/bar1d/case_f.json", -2.52e-07, -2.60e-07, 2.52e-07},
      {"jobs/bar1d/case_g.json", -2.58e-07, -2.60e-07, 2.58e-07},
  };
  for (const auto& row : rows) {
    const Result r = run_job(row.job);
    const auto& itf = right_interface(r);
    EXPECT_PRINTS_AS(r.sum_F[0], row.sum_F, 3) << row.job;
    EXPECT_PRINTS_AS((*r.F_analytical)[0], row.F, 3) << row.job;
    EXPECT_PRINTS_AS(*itf.tau_num + *itf.t_num, row.tau_plus_t, 3) << row.job;
  }
}

TEST(Identity81, SumOfReactionsIsMinusSumOfInterfaceTractions) {
  // (81) holds exactly (to rounding) for every field: the FEM rows telescope and PD-PD bonds cancel.
  for (const char* c : {"a", "b", "c", "d", "e", "f", "g", "h", "i"}) {
    const Result r = run_job(std::string("jobs/bar1d/case_") + c + ".json");
    double tractions = 0.0;
    for (const auto& itf : r.interfaces) tractions += *itf.tau_num + *itf.t_num;
    EXPECT_NEAR(r.sum_F[0], -tractions, 1e-12 * r.sum_abs_F[0]) << "case " << c;
    EXPECT_EQ(r.interfaces.size(), 2u);
  }
}

TEST(Remark1, ScaledSumMatchesEq84) {
  // (84): (tau_num + t_num)/delta^2 = (1/4!) (1 - 1/m^2) E u'''(x_IR) with u''' = 2a/X1^2.
  const double a = 1e-4, X1 = 17.0, u3 = 2 * a / (X1 * X1);
  for (const char* c : {"e", "f", "g", "h", "i"}) {
    const Result r = run_job(std::string("jobs/bar1d/case_") + c + ".json");
    const auto& itf = right_interface(r);
    const double predicted = (1.0 / 24.0) * (1.0 - 1.0 / (r.m * r.m)) * 1.0 * u3;
    // The cubic's higher derivatives vanish, so (84) is exact here up to rounding (sum F is a
    // difference of terms ~1e4 times larger).
    EXPECT_NEAR((*itf.tau_num + *itf.t_num) / (r.horizon * r.horizon), predicted, 1e-7 * std::fabs(predicted)) << c;
    EXPECT_NEAR(r.sum_F[0] / (r.horizon * r.horizon), -predicted, 1e-7 * std::fabs(predicted)) << c;
  }
}

TEST(TableB12, NonlocalTractionAtX0) {
  // Interface x0 = 20.5 of the coupled bar (delta = 3, dx = 1, alpha = 1): PD nodes 18..20, FEM 21..23.
  const double a = 1e-4, X1 = 17.0, x0 = 20.5, E = 1.0, delta = 3.0;
  struct Row { const char* u; double tau_num; double t; double du; double u3; };
  const Row rows[] = {
      {"a*x", 1.00e-04, 1.00e-04, a, 0.0},
      {"a/(2*X1)*x^2", 1.21e-04, 1.21e-04, a * x0 / X1, 0.0},
      {"a/(3*X1^2)*x^3", 1.46e-04, 1.45e-04, a * x0 * x0 / (X1 * X1), 2 * a / (X1 * X1)},
  };
  auto doc = ccmpd::testing::load_json("jobs/bar1d/case_e.json");
  for (const auto& row : rows) {
    doc["displacement"]["u"] = {row.u};
    const Spec spec = ccmpd::testing::parse_or_fail(doc);
    const auto model = bar1d::Model::from_spec(spec);
    auto field = ExpressionField::compile(spec.displacement.u, spec.displacement.params);
    std::vector<double> u(model.nodes());
    for (std::size_t i = 0; i < u.size(); ++i) u[i] = field->value(0, model.x(i));
    const double tau = bar1d::tau_num(model, u, x0, +1);
    // (B.8): tau = E u'(x0) + (1/12)(3 - alpha)/(5 - alpha) E delta^2 u'''(x0), exact for cubics.
    const double tau_analytical = E * row.du + (1.0 / 12.0) * (2.0 / 4.0) * E * delta * delta * row.u3;
    EXPECT_PRINTS_AS(tau, row.tau_num, 3) << row.u;
    EXPECT_PRINTS_AS(tau_analytical, row.tau_num, 3) << row.u;
    EXPECT_PRINTS_AS(E * row.du, row.t, 3) << row.u;
    // The printed errors are ~1e-20: the discrete traction is exact for these polynomials.
    EXPECT_LT(std::fabs(tau - tau_analytical), 1e-18) << row.u;
  }
}
