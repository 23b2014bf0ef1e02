// Unit tier for plate2d: partial areas (disk ∩ cell), the Q4 element, gamma (B.39), constants.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "laws/micromodulus.hpp"
#include "mesh/partial_area.hpp"
#include "scenes/plate2d.hpp"
#include "laws/q4_element.hpp"

using namespace ccmpd;

namespace {

// Midpoint subsampling of the indicator of the disk over the rectangle, n x n samples.
double subsampled_area(double R, double x0, double x1, double y0, double y1, int n) {
  const double hx = (x1 - x0) / n, hy = (y1 - y0) / n;
  long count = 0;
  for (int a = 0; a < n; ++a) {
    const double x = x0 + (a + 0.5) * hx;
    for (int b = 0; b < n; ++b) {
      const double y = y0 + (b + 0.5) * hy;
      count += (x * x + y * y <= R * R);
    }
  }
  return static_cast<double>(count) * hx * hy;
}

}  // namespace

TEST(Plate2dPartialArea, LimitCases) {
  const double pi = std::numbers::pi;
  EXPECT_NEAR(disk_rect_area(1.0, -2, 2, -2, 2), pi, 1e-15);              // disk inside
  EXPECT_NEAR(disk_rect_area(1.0, -0.5, 0.5, -0.5, 0.5), 1.0, 1e-15);     // cell inside
  EXPECT_NEAR(disk_rect_area(1.0, 0, 2, -2, 2), pi / 2, 1e-15);           // half disk
  EXPECT_NEAR(disk_rect_area(1.0, 0, 2, 0, 2), pi / 4, 1e-15);            // quarter disk
  EXPECT_NEAR(disk_rect_area(2.0, -3, 3, 1, 3), 4 * std::acos(0.5) - std::sqrt(3.0), 1e-14);  // segment
  EXPECT_EQ(disk_rect_area(1.0, 0.8, 1.8, 0.8, 1.8), 0.0);                // box meets bounding square only
  EXPECT_EQ(disk_rect_area(1.0, 1.0, 2.0, -1, 1), 0.0);                   // tangent
}

TEST(Plate2dPartialArea, AgreesWithFineSubsampling) {
  // Cells of edge 0.25 around a disk of radius 0.75 (m = 3) and of a non-integer horizon.
  for (double delta : {0.75, 0.625, 0.8123}) {  // 0.625: the circle touches cell edges
    const double dx = 0.25;
    const int n = 1500;
    for (int di = 0; di <= 3; ++di)
      for (int dj = 0; dj <= 3; ++dj) {
        const double x0 = di * dx - dx / 2, y0 = dj * dx - dx / 2;
        const double exact = disk_rect_area(delta, x0, x0 + dx, y0, y0 + dx);
        const double sampled = subsampled_area(delta, x0, x0 + dx, y0, y0 + dx, n);
        // Midpoint counting errs only in the ~ (arc length)/h sample cells the arc crosses, by less
        // than h^2 each and with random signs: ~ 4e-7 here; a wrong formula errs by > 1e-4.
        EXPECT_NEAR(exact, sampled, 1e-5) << delta << " " << di << "," << dj;
      }
  }
}

TEST(Plate2dPartialArea, FamilyAreasSumToTheDisk) {
  // sum_j A_j^(i) + own-cell part = pi delta^2, for integer and non-integer m.
  for (double m : {1.0, 2.5, 3.0, 3.7, 4.0, 5.0, 6.0, 7.0, 8.0}) {
    const double dx = 0.25, delta = m * dx;
    double sum = cell_partial_area(delta, dx, 0, 0);
    for (const auto& e : family_stencil(delta, dx)) sum += e.area;
    EXPECT_NEAR(sum, std::numbers::pi * delta * delta, 1e-14 * delta * delta) << "m = " << m;
  }
}

TEST(Plate2dPartialArea, FamilyIsEveryNodeWhoseCellMeetsTheDisk) {
  const double dx = 0.25, delta = 0.75;
  const auto st = family_stencil(delta, dx);
  EXPECT_EQ(st.size(), 44u);  // m = 3: 28 nodes with |xi| <= delta plus 16 whose cells the circle cuts
  for (int di = -5; di <= 5; ++di)
    for (int dj = -5; dj <= 5; ++dj) {
      if (di == 0 && dj == 0) continue;
      // Nearest point of the cell to the disk centre.
      const double nx = std::fmax(0.0, (std::abs(di) - 0.5) * dx), ny = std::fmax(0.0, (std::abs(dj) - 0.5) * dx);
      const bool meets = std::hypot(nx, ny) < delta;
      bool listed = false;
      for (const auto& e : st) listed = listed || (e.di == di && e.dj == dj);
      EXPECT_EQ(listed, meets) << di << "," << dj;
    }
}

TEST(Plate2dQ4, MatchesTheClosedFormSquareElement) {
  // Square Q4, plane stress: K = E h/(1 - nu^2) [k1 ... k8] (first row), the classical closed form.
  const double E = 2.0, nu = 0.3, h = 0.5;
  const auto K = q4_plane_stress_stiffness(E, nu, h);
  const double k[8] = {0.5 - nu / 6, 0.125 + nu / 8, -0.25 - nu / 12, -0.125 + 3 * nu / 8,
                       -0.25 + nu / 12, -0.125 - nu / 8, nu / 6, 0.125 - 3 * nu / 8};
  const double f = E * h / (1 - nu * nu);
  for (int q = 0; q < 8; ++q) EXPECT_NEAR(K[static_cast<std::size_t>(q)], f * k[q], 1e-15) << q;
  for (int p = 0; p < 8; ++p)
    for (int q = 0; q < 8; ++q) EXPECT_NEAR(K[8u * p + q], K[8u * q + p], 1e-15);
}

TEST(Plate2dQ4, RigidModesAndUniformStrainEnergy) {
  const double E = 1.0, nu = 1.0 / 3.0, h = 1.0;
  const auto K = q4_plane_stress_stiffness(E, nu, h);
  // Corner coordinates of a unit square (the element does not depend on the edge).
  const double X[4] = {0, 1, 1, 0}, Y[4] = {0, 0, 1, 1};
  auto apply = [&](auto u) {
    std::array<double, 8> v{}, f{};
    for (int a = 0; a < 4; ++a) { const auto w = u(X[a], Y[a]); v[2u * a] = w[0]; v[2u * a + 1] = w[1]; }
    for (int p = 0; p < 8; ++p)
      for (int q = 0; q < 8; ++q) f[static_cast<std::size_t>(p)] += K[8u * p + q] * v[static_cast<std::size_t>(q)];
    double energy = 0;
    for (int p = 0; p < 8; ++p) energy += 0.5 * v[static_cast<std::size_t>(p)] * f[static_cast<std::size_t>(p)];
    double fmax = 0;
    for (double x : f) fmax = std::fmax(fmax, std::fabs(x));
    return std::pair{fmax, energy};
  };
  EXPECT_LT(apply([](double, double) { return std::array<double, 2>{1.0, -2.0}; }).first, 1e-15);
  EXPECT_LT(apply([](double x, double y) { return std::array<double, 2>{-y, x}; }).first, 1e-15);
  // u = (ex x, ey y) + shear g: energy = (1/2) eps . D eps per unit area and thickness.
  const double ex = 1e-3, ey = -2e-3, g = 5e-4;
  const double f = E / (1 - nu * nu);
  const double expected = 0.5 * f * (ex * ex + ey * ey + 2 * nu * ex * ey + (1 - nu) / 2 * g * g);
  EXPECT_NEAR(apply([&](double x, double y) { return std::array<double, 2>{ex * x + g * y, ey * y}; }).second, expected, 1e-18);
}

TEST(Plate2dGamma, AppendixB21Values) {
  // (B.39) printed with 10 decimals, truncated: m = 3 -> 0.9784710341, m = 8 -> 0.9974762599.
  auto truncated = [](double g) { return std::floor(g * 1e10) / 1e10; };
  EXPECT_DOUBLE_EQ(truncated(plate2d::gamma_auto(0.75, 0.25, 3.0)), 0.9784710341);
  EXPECT_DOUBLE_EQ(truncated(plate2d::gamma_auto(0.75, 0.75 / 8, 3.0)), 0.9974762599);
  // It depends on m only (the sums are scale-free for fixed m).
  EXPECT_NEAR(plate2d::gamma_auto(0.1875, 0.1875 / 8, 3.0), plate2d::gamma_auto(0.75, 0.75 / 8, 3.0), 1e-14);
  // gamma -> 1 as m grows (the discrete traction converges to (B.30)).
  double prev = 0;
  for (int m = 3; m <= 8; ++m) {
    const double g = plate2d::gamma_auto(0.75, 0.75 / m, 3.0);
    EXPECT_GT(g, prev);
    EXPECT_LT(g, 1.0);
    prev = g;
  }
}

TEST(Plate2dConstants, MicromodulusAndTractionDiscrepancy) {
  const double pi = std::numbers::pi;
  EXPECT_NEAR(micromodulus_2d(1.0, 0.75, 3.0), 9.0 / (pi * 0.75 * 0.75 * 0.75), 1e-14);  // (85) without gamma
  EXPECT_NEAR(plate2d::traction_discrepancy_2d(1.0, 3.0), 2.0 / (5 * pi) * 3.0 / 4.0, 1e-16);  // (72)
}
