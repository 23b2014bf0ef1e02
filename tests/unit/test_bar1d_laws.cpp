// Unit tier: the 1D laws in closed form, the assembled operator against system (7), and the
// operator against finite differences of the internal force.
#include <cmath>

#include "scenes/bar1d.hpp"
#include "laws/bond_law.hpp"
#include "laws/fem_element.hpp"
#include "laws/micromodulus.hpp"
#include "test_support.hpp"

using namespace ccmpd;

TEST(Micromodulus1D, Eq78AndA12) {
  EXPECT_DOUBLE_EQ(micromodulus_1d(1.0, 3.0, 1.0), 2.0 / 9.0);          // (78): c = 2E/delta^2
  EXPECT_DOUBLE_EQ(micromodulus_1d(2.0, 2.0, 0.0), 3.0 * 2.0 / 8.0);    // (A.12), alpha = 0
  EXPECT_DOUBLE_EQ(micromodulus_1d(1.0, 0.5, 2.0), 1.0 / 0.5);          // (A.12), alpha = 2
  // (A.8): (1/2) int_{-delta}^{delta} c/|xi|^alpha xi^2 dxi = E, by the closed form (A.10).
  for (double alpha : {0.0, 0.5, 1.0, 2.0}) {
    const double delta = 1.7, c = micromodulus_1d(3.0, delta, alpha);
    EXPECT_NEAR(c * std::pow(delta, 3 - alpha) / (3 - alpha), 3.0, 1e-14);
  }
}

TEST(PartialLength, PaperCorrectionForIntegerM) {
  EXPECT_DOUBLE_EQ(partial_length(1.0, 1.0, 3.0), 1.0);
  EXPECT_DOUBLE_EQ(partial_length(2.0, 1.0, 3.0), 1.0);
  EXPECT_DOUBLE_EQ(partial_length(3.0, 1.0, 3.0), 0.5);  // m-th neighbour at exactly delta: dx/2
  EXPECT_DOUBLE_EQ(partial_length(4.0, 1.0, 3.0), 0.0);
  EXPECT_NEAR(partial_length(3.0, 1.0, 3.2), 0.7, 1e-15);  // non-integer m: exact cell overlap
  EXPECT_NEAR(partial_length(4.0, 1.0, 3.6), 0.1, 1e-15);
}

TEST(BarElement, TwoNodeStiffness) {
  const auto k = bar_element_stiffness(2.0, 1.0, 0.5);
  EXPECT_DOUBLE_EQ(k[0], 4.0);
  EXPECT_DOUBLE_EQ(k[1], -4.0);
  EXPECT_DOUBLE_EQ(k[3], 4.0);
}

namespace {

Spec bar_spec(double L, double dx, double m, double lo, double hi, double alpha = 1.0, double E = 1.0) {
  nlohmann::json doc = {{"scene", "bar1d"},
                        {"grid", {{"length", L}, {"dx", dx}}},
                        {"m", m},
                        {"pd_region", {{"min", {lo}}, {"max", {hi}}}},
                        {"material", {{"E", E}}},
                        {"pd_model", {{"alpha", alpha}}},
                        {"displacement", {{"u", {"0"}}}}};
  return ccmpd::testing::parse_or_fail(doc);
}

}  // namespace

TEST(Bar1dOperator, ReproducesSystem7) {
  // Fig. 1: delta = 2 dx, c(|xi|) = c/|xi|; PD rows -p/4, -p, 5p/2, -p, -p/4 with p = c A^2 dx.
  const Spec spec = bar_spec(14.0, 1.0, 2.0, 4.0, 10.0);
  const auto model = bar1d::Model::from_spec(spec);
  const auto K = bar1d::assemble_stiffness(model);
  const double l = 1.0, p = model.c * 1.0;
  // Node 3 is the last FEM node (fig. 1's node 4): -l, 2l, -l.
  EXPECT_DOUBLE_EQ(K.coeff(3, 2), -l);
  EXPECT_DOUBLE_EQ(K.coeff(3, 3), 2 * l);
  EXPECT_DOUBLE_EQ(K.coeff(3, 4), -l);
  EXPECT_DOUBLE_EQ(K.coeff(3, 5), 0.0);
  // Node 4 is the first PD node (fig. 1's node 5): bonds to FEM nodes 2 and 3 too.
  EXPECT_DOUBLE_EQ(K.coeff(4, 2), -p / 4);
  EXPECT_DOUBLE_EQ(K.coeff(4, 3), -p);
  EXPECT_DOUBLE_EQ(K.coeff(4, 4), 2.5 * p);
  EXPECT_DOUBLE_EQ(K.coeff(4, 5), -p);
  EXPECT_DOUBLE_EQ(K.coeff(4, 6), -p / 4);
  EXPECT_DOUBLE_EQ(K.coeff(0, 0), l);  // free bar end
}

TEST(Bar1dOperator, MatrixFreeEqualsAssembled) {
  const Spec spec = bar_spec(30.0, 0.5, 5.0, 8.0, 21.0, 0.5);
  const auto model = bar1d::Model::from_spec(spec);
  const auto K = bar1d::assemble_stiffness(model);
  std::vector<double> u(model.nodes());
  for (std::size_t i = 0; i < u.size(); ++i) u[i] = std::sin(0.3 * static_cast<double>(i)) + 0.01 * static_cast<double>(i * i);
  const auto F = bar1d::apply_stiffness(model, u);
  Eigen::Map<const Eigen::VectorXd> uv(u.data(), static_cast<Eigen::Index>(u.size()));
  const Eigen::VectorXd Fk = K * uv;
  for (std::size_t i = 0; i < u.size(); ++i) EXPECT_NEAR(F[i], Fk[static_cast<Eigen::Index>(i)], 1e-13 * (1 + std::fabs(F[i])));
}

TEST(Bar1dOperator, TangentEqualsFiniteDifferenceOfInternalForce) {
  const Spec spec = bar_spec(20.0, 1.0, 3.0, 6.0, 13.0, 1.0, 2.5);
  const auto model = bar1d::Model::from_spec(spec);
  const auto K = bar1d::assemble_stiffness(model);
  std::vector<double> u(model.nodes());
  for (std::size_t i = 0; i < u.size(); ++i) u[i] = 1e-3 * std::cos(0.7 * static_cast<double>(i));
  const auto F0 = bar1d::apply_stiffness(model, u);
  const double h = 1e-6;
  for (std::size_t j = 0; j < u.size(); j += 3) {
    auto up = u;
    auto um = u;
    up[j] += h;
    um[j] -= h;
    const auto Fp = bar1d::apply_stiffness(model, up), Fm = bar1d::apply_stiffness(model, um);
    for (std::size_t i = 0; i < u.size(); ++i) {
      const double fd = (Fp[i] - Fm[i]) / (2 * h);
      EXPECT_NEAR(fd, K.coeff(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)), 1e-8) << i << "," << j;
    }
  }
  (void)F0;
}

TEST(Bar1dOperator, CouplingRuleKeepsRowsPure) {
  // FEM rows reach only their element neighbours; PD rows never contain a bar-element term.
  const Spec spec = bar_spec(30.0, 1.0, 3.0, 10.0, 20.0);
  const auto model = bar1d::Model::from_spec(spec);
  const auto K = bar1d::assemble_stiffness(model);
  for (Eigen::Index i = 0; i < K.rows(); ++i) {
    const bool pd = model.kind[static_cast<std::size_t>(i)] == NodeKind::pd;
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(K, i); it; ++it) {
      const auto dist = std::abs(it.col() - i);
      if (pd) EXPECT_LE(dist, 3);
      else EXPECT_LE(dist, 1);
    }
    // Every row annihilates constants (rigid translation).
    EXPECT_NEAR(K.row(i).sum(), 0.0, 1e-15);
  }
}
