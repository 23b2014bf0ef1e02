// The 3D PDDO (second-order basis, 9 monomials, Gaussian weight, alive bonds only) and the D2(u)
// indicator (90) generalised to 3D: exact first and second derivatives of quadratic fields,
// D2 = 0 for linear fields, derivatives that do not reach across cut bonds, zeros outside the
// core and where the family is too small.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>

#include "models/pddo.hpp"
#include "models/state_based_3d.hpp"

using namespace ccmpd;

namespace {

constexpr double kE = 35e9, kNu = 0.2;

// A quadratic field per component: u_k(x) = c_k + g_k . x + x^T H_k x / 2 (H_k symmetric).
struct Quadratic {
  double c[3];
  double g[3][3];
  double H[3][3][3];
  double value(int k, const std::array<double, 3>& x) const {
    double v = c[k];
    for (int a = 0; a < 3; ++a) {
      v += g[k][a] * x[static_cast<std::size_t>(a)];
      for (int b = 0; b < 3; ++b) v += 0.5 * H[k][a][b] * x[static_cast<std::size_t>(a)] * x[static_cast<std::size_t>(b)];
    }
    return v;
  }
  double gradient(int k, int a, const std::array<double, 3>& x) const {
    double v = g[k][a];
    for (int b = 0; b < 3; ++b) v += H[k][a][b] * x[static_cast<std::size_t>(b)];
    return v;
  }
  double d2_sum() const {  // the indicator: |xx| + |yy| + |zz| + |xy| + |yz| + |zx| per component
    double s = 0.0;
    for (int k = 0; k < 3; ++k)
      s += std::fabs(H[k][0][0]) + std::fabs(H[k][1][1]) + std::fabs(H[k][2][2]) + std::fabs(H[k][0][1]) + std::fabs(H[k][1][2]) +
           std::fabs(H[k][2][0]);
    return s;
  }
};

Quadratic make_quadratic(double scale) {
  Quadratic q{};
  const double hs[3][6] = {{3.0, -2.0, 5.0, 1.5, -0.7, 2.2}, {-4.0, 1.0, 0.5, -3.3, 2.7, -1.1}, {2.5, 6.0, -1.5, 0.9, 1.8, -2.4}};
  for (int k = 0; k < 3; ++k) {
    q.c[k] = 0.1 * (k + 1);
    for (int a = 0; a < 3; ++a) q.g[k][a] = 0.3 * (a + 1) - 0.2 * k;
    const double* h = hs[k];
    const double Hk[3][3] = {{h[0], h[3], h[5]}, {h[3], h[1], h[4]}, {h[5], h[4], h[2]}};
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) q.H[k][a][b] = scale * Hk[a][b];
  }
  return q;
}

std::vector<double> sample(const lps3d::Model& m, const Quadratic& q, double x_jump = 1e300) {
  std::vector<double> u(3 * m.nodes());
  for (std::size_t p = 0; p < m.nodes(); ++p) {
    const auto x = m.mesh.x(p);
    for (int k = 0; k < 3; ++k) u[3 * p + static_cast<std::size_t>(k)] = q.value(k, x) + (x[0] > x_jump ? 0.01 * (k + 1) : 0.0);
  }
  return u;
}

// Uniform box 100 x 80 x 60 mm, dx = 10 mm (11 x 9 x 7 nodes), all in the core.
lps3d::Model box_model(double m, const std::function<bool(const std::array<double, 3>&, const std::array<double, 3>&)>& cut = nullptr) {
  const double dx = 0.01;
  const auto mesh = mesh3d::make_graded_box({0.1, 0.08, 0.06}, {0, 0, 0}, {0.1, 0.08, 0.06}, dx, 1.2, 4 * dx);
  return lps3d::Model::make(mesh, kE, kNu, m * dx, 1.0, nullptr, cut);
}

// Max relative error of the PDDO derivatives against q over all nodes; counts the nodes with a
// regular moment matrix (non-zero output).
double max_error(const lps3d::Model& m, const std::vector<double>& u, const Quadratic& q, std::size_t& regular,
                 const std::function<const Quadratic&(const std::array<double, 3>&)>& which = nullptr) {
  double worst = 0.0;
  regular = 0;
  for (std::size_t p = 0; p < m.nodes(); ++p) {
    const auto d = pddo::derivatives_3d(m, u, p);
    bool any = false;
    for (double v : d) any = any || v != 0.0;
    if (!any) continue;
    ++regular;
    const auto x = m.mesh.x(p);
    const Quadratic& Q = which ? which(x) : q;
    for (int k = 0; k < 3; ++k) {
      double gscale = 0.0, hscale = 0.0;
      for (int a = 0; a < 3; ++a) {
        gscale = std::max(gscale, std::fabs(Q.gradient(k, a, x)));
        for (int b = 0; b < 3; ++b) hscale = std::max(hscale, std::fabs(Q.H[k][a][b]));
      }
      if (hscale == 0.0) hscale = 1.0;  // linear field: absolute error of the second derivatives [1/m]
      const auto K = static_cast<std::size_t>(9 * k);
      for (int a = 0; a < 3; ++a) worst = std::max(worst, std::fabs(d[K + static_cast<std::size_t>(a)] - Q.gradient(k, a, x)) / gscale);
      const double expect[6] = {Q.H[k][0][0], Q.H[k][1][1], Q.H[k][2][2], Q.H[k][0][1], Q.H[k][1][2], Q.H[k][2][0]};
      for (int a = 0; a < 6; ++a) worst = std::max(worst, std::fabs(d[K + 3 + static_cast<std::size_t>(a)] - expect[a]) / hscale);
    }
  }
  return worst;
}

}  // namespace

TEST(Pddo3d, QuadraticFieldIsDifferentiatedExactly) {
  for (double m : {2.0, 3.0}) {
    const auto model = box_model(m);
    const Quadratic q = make_quadratic(10.0);
    const auto u = sample(model, q);
    std::size_t regular = 0;
    const double err = max_error(model, u, q, regular);
    // Every node (surface and corner families are one-sided but still fix the nine coefficients).
    EXPECT_EQ(regular, model.nodes()) << "m = " << m;
    EXPECT_LT(err, 1e-8) << "m = " << m;
    const auto D = pddo::d2_indicator_3d(model, u);
    for (std::size_t p = 0; p < model.nodes(); ++p) ASSERT_NEAR(D[p], q.d2_sum(), 1e-8 * q.d2_sum()) << "node " << p << ", m = " << m;
    std::printf("pddo 3d, m = %g: max relative derivative error %.2e over %zu nodes, D2 = %.6g (exact %.6g)\n", m, err, regular,
                D[model.nodes() / 2], q.d2_sum());
  }
}

TEST(Pddo3d, LinearFieldHasNoSecondDerivatives) {
  const auto model = box_model(3.0);
  const Quadratic q = make_quadratic(0.0);  // H = 0: u linear, gradients of order 1
  const auto u = sample(model, q);
  std::size_t regular = 0;
  EXPECT_LT(max_error(model, u, q, regular), 1e-10);
  const auto D = pddo::d2_indicator_3d(model, u);
  double worst = 0.0;
  for (double v : D) worst = std::max(worst, v);
  // Rounding only: a gradient of 1 varying over one cell would give D2 ~ 1/dx = 100.
  EXPECT_LT(worst, 1e-8);
  std::printf("pddo 3d: D2 of a linear field at most %.2e\n", worst);
}

TEST(Pddo3d, DerivativesDoNotReachAcrossCutBonds) {
  // Every bond crossing the plane x = 0.055 is cut; the field is a different quadratic on each
  // side with a jump across the plane. With alive bonds only, each side sees its own quadratic.
  const double xc = 0.055;
  auto cut = [&](const std::array<double, 3>& a, const std::array<double, 3>& b) { return (a[0] < xc) != (b[0] < xc); };
  const auto model = box_model(3.0, cut);
  const Quadratic left = make_quadratic(10.0), right = make_quadratic(-7.0);
  std::vector<double> u(3 * model.nodes());
  for (std::size_t p = 0; p < model.nodes(); ++p) {
    const auto x = model.mesh.x(p);
    for (int k = 0; k < 3; ++k) u[3 * p + static_cast<std::size_t>(k)] = (x[0] < xc ? left : right).value(k, x) + (x[0] < xc ? 0.0 : 0.05);
  }
  std::size_t regular = 0;
  const double err =
      max_error(model, u, left, regular, [&](const std::array<double, 3>& x) -> const Quadratic& { return x[0] < xc ? left : right; });
  EXPECT_EQ(regular, model.nodes());
  EXPECT_LT(err, 1e-8);
  // Without the cut the same field is not quadratic near the plane: the indicator is far off there.
  const auto whole = box_model(3.0);
  const auto D = pddo::d2_indicator_3d(whole, u);
  std::size_t p_near = whole.mesh.index(5, 4, 3);  // x = 0.05, next to the plane
  ASSERT_NEAR(whole.mesh.x(p_near)[0], 0.05, 1e-12);
  EXPECT_GT(std::fabs(D[p_near] - left.d2_sum()), 0.01 * left.d2_sum());
  std::printf("pddo 3d: D2 next to the plane %.6g with the cut, %.6g without (left side exact %.6g)\n",
              pddo::d2_indicator_3d(model, u)[p_near], D[p_near], left.d2_sum());
}

TEST(Pddo3d, ZeroOutsideTheCoreAndForTooSmallFamilies) {
  // delta = dx: six neighbours cannot fix nine coefficients.
  const auto small = box_model(1.0);
  const Quadratic q = make_quadratic(10.0);
  const auto D1 = pddo::d2_indicator_3d(small, sample(small, q));
  for (double v : D1) ASSERT_EQ(v, 0.0);
  // Graded mesh: nodes outside the uniform core get 0, core nodes the exact value.
  const double dx = 0.01;
  const auto mesh = mesh3d::make_graded_box({0.2, 0.08, 0.06}, {0.05, 0, 0}, {0.15, 0.08, 0.06}, dx, 1.3, 3 * dx);
  const auto model = lps3d::Model::make(mesh, kE, kNu, 3 * dx, 1.0, nullptr, nullptr);
  const auto D = pddo::d2_indicator_3d(model, sample(model, q));
  std::size_t inside = 0, outside = 0;
  for (std::size_t p = 0; p < model.nodes(); ++p) {
    if (model.core(p) < 0) {
      ++outside;
      EXPECT_EQ(D[p], 0.0);
    } else {
      ++inside;
      EXPECT_NEAR(D[p], q.d2_sum(), 1e-8 * q.d2_sum());
    }
  }
  EXPECT_GT(inside, 0u);
  EXPECT_GT(outside, 0u);
}

TEST(Pddo3d, TheFieldOfARangeIsThePerNodeDerivativesWithTheSharedFactorization) {
  // d2_indicator factorizes the moment matrix of a whole-stencil family once and gives it to every
  // node whose family is whole; derivatives_3d builds each node's own. Both must give the same
  // numbers, bit for bit, at interior nodes (shared), surface and cut nodes (their own), and a
  // range [first, last) is that part of the whole field.
  const auto cut = [](const std::array<double, 3>& a, const std::array<double, 3>& b) { return (a[0] - 0.05) * (b[0] - 0.05) < 0; };
  const auto model = box_model(3.0, cut);
  const Quadratic q = make_quadratic(10.0);
  const auto u = sample(model, q);
  const auto D = pddo::d2_indicator_3d(model, u);
  std::size_t whole = 0;
  for (std::size_t p = 0; p < model.nodes(); ++p) {
    const auto d = pddo::derivatives_3d(model, u, p);
    double sum = 0.0;
    for (std::size_t k = 0; k < 3; ++k)
      for (std::size_t a = 3; a < 9; ++a) sum += std::fabs(d[9 * k + a]);
    ASSERT_EQ(D[p], sum) << "node " << p;
    std::size_t bonds = 0;
    for (std::size_t s = 0; s < model.S(); ++s) bonds += model.bond_alive(p, s) && model.neighbour(p, s) >= 0;
    whole += bonds == model.S();
  }
  EXPECT_GT(whole, 0u);                // some families share the factorization ...
  EXPECT_LT(whole, model.nodes() / 2);  // ... most of this small box's are cut or at a surface
  const std::size_t first = model.nodes() / 3, last = 2 * model.nodes() / 3;
  const auto part = pddo::d2_indicator(model, u, first, last);
  ASSERT_EQ(part.size(), last - first);
  for (std::size_t p = first; p < last; ++p) ASSERT_EQ(part[p - first], D[p]) << "node " << p;
}
