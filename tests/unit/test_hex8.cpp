// Hex8 element (issue 7): symmetry, rigid-body null space, energy of a uniform strain equal to the
// classical one, and the patch test on a graded structured mesh (mesh3d).
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <Eigen/SparseLU>
#include <cmath>

#include "laws/hex8_element.hpp"
#include "mesh/mesh3d.hpp"

using namespace ccmpd;

namespace {

std::array<double, 3> corner_x(int a, double hx, double hy, double hz) {
  const auto& o = hex8_corners[static_cast<std::size_t>(a)];
  return {o[0] * hx, o[1] * hy, o[2] * hz};
}

// Linear field u = c + A x on the corners.
Eigen::VectorXd linear_field(const Eigen::Matrix3d& A, const Eigen::Vector3d& c, double hx, double hy, double hz) {
  Eigen::VectorXd u(24);
  for (int a = 0; a < 8; ++a) {
    const auto x = corner_x(a, hx, hy, hz);
    const Eigen::Vector3d v = c + A * Eigen::Vector3d(x[0], x[1], x[2]);
    u.segment<3>(3 * a) = v;
  }
  return u;
}

Eigen::MatrixXd as_matrix(const std::array<double, 576>& K) {
  Eigen::MatrixXd M(24, 24);
  for (int p = 0; p < 24; ++p)
    for (int q = 0; q < 24; ++q) M(p, q) = K[static_cast<std::size_t>(24 * p + q)];
  return M;
}

}  // namespace

TEST(Hex8, SymmetricWithSixRigidModesAndEighteenPositive) {
  const double E = 35e9, nu = 0.2, hx = 0.0025, hy = 0.004, hz = 0.0071;
  const Eigen::MatrixXd K = as_matrix(hex8_stiffness(E, nu, hx, hy, hz));
  EXPECT_LE((K - K.transpose()).cwiseAbs().maxCoeff(), 1e-14 * K.cwiseAbs().maxCoeff());
  // Translations and infinitesimal rotations give no force.
  for (int t = 0; t < 6; ++t) {
    Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    if (t < 3) c[t] = 1e-3;
    else {
      const int i = (t - 3 + 1) % 3, j = (t - 3 + 2) % 3;
      A(i, j) = 1e-3;
      A(j, i) = -1e-3;
    }
    const Eigen::VectorXd f = K * linear_field(A, c, hx, hy, hz);
    EXPECT_LE(f.cwiseAbs().maxCoeff(), 1e-12 * E * 1e-3 * hx) << "rigid mode " << t;
  }
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(0.5 * (K + K.transpose()));
  const auto& ev = eig.eigenvalues();
  const double top = ev.maxCoeff();
  int zero = 0, positive = 0;
  for (int k = 0; k < 24; ++k) {
    if (std::fabs(ev[k]) < 1e-10 * top) ++zero;
    else if (ev[k] > 0) ++positive;
  }
  EXPECT_EQ(zero, 6);
  EXPECT_EQ(positive, 18);
}

TEST(Hex8, UniformStrainEnergyIsClassical) {
  const double E = 35e9, nu = 0.2, hx = 0.003, hy = 0.005, hz = 0.002;
  const Eigen::MatrixXd K = as_matrix(hex8_stiffness(E, nu, hx, hy, hz));
  Eigen::Matrix3d eps;
  eps << 1e-4, 3e-5, -2e-5, 3e-5, -4e-5, 6e-5, -2e-5, 6e-5, 2.5e-5;
  const Eigen::VectorXd u = linear_field(eps, Eigen::Vector3d::Zero(), hx, hy, hz);
  const double U_fem = 0.5 * u.dot(K * u);
  const double lambda = E * nu / ((1 + nu) * (1 - 2 * nu)), mu = E / (2 * (1 + nu));
  const double W = 0.5 * lambda * eps.trace() * eps.trace() + mu * (eps.array() * eps.array()).sum();
  EXPECT_NEAR(U_fem, W * hx * hy * hz, 1e-12 * W * hx * hy * hz);
}

TEST(Hex8, PatchTestOnGradedMesh) {
  // A box with a uniform core and graded ends on every axis; the boundary nodes carry a general
  // linear field; the interior solved from K u = 0 must reproduce it.
  const auto mesh = mesh3d::make_graded_box({0.1, 0.06, 0.05}, {0.03, 0.02, 0.01}, {0.06, 0.04, 0.03}, 0.01, 1.4, 0.03);
  for (int a = 0; a < 3; ++a) ASSERT_GT(mesh.n(a), mesh.core_hi[static_cast<std::size_t>(a)] - mesh.core_lo[static_cast<std::size_t>(a)] + 1);
  const std::size_t n = mesh.nodes();
  const double E = 1e3, nu = 0.3;
  std::vector<Eigen::Triplet<double>> trip;
  for (std::size_t c = 0; c < mesh.cells(); ++c) {
    const auto q = mesh.cell_ijk(c);
    const double hx = mesh.coord[0][q[0] + 1] - mesh.coord[0][q[0]];
    const double hy = mesh.coord[1][q[1] + 1] - mesh.coord[1][q[1]];
    const double hz = mesh.coord[2][q[2] + 1] - mesh.coord[2][q[2]];
    const auto ke = hex8_stiffness(E, nu, hx, hy, hz);
    std::array<std::size_t, 8> nodes{};
    for (std::size_t a = 0; a < 8; ++a)
      nodes[a] = mesh.index(q[0] + static_cast<std::size_t>(hex8_corners[a][0]), q[1] + static_cast<std::size_t>(hex8_corners[a][1]),
                            q[2] + static_cast<std::size_t>(hex8_corners[a][2]));
    for (std::size_t a = 0; a < 8; ++a)
      for (std::size_t b = 0; b < 8; ++b)
        for (std::size_t r = 0; r < 3; ++r)
          for (std::size_t t = 0; t < 3; ++t)
            trip.emplace_back(static_cast<int>(3 * nodes[a] + r), static_cast<int>(3 * nodes[b] + t), ke[(3 * a + r) * 24 + 3 * b + t]);
  }
  Eigen::SparseMatrix<double> K(static_cast<int>(3 * n), static_cast<int>(3 * n));
  K.setFromTriplets(trip.begin(), trip.end());
  Eigen::Matrix3d A;
  A << 1e-3, 2e-4, -3e-4, 5e-4, -7e-4, 1e-4, -2e-4, 3e-4, 4e-4;
  const Eigen::Vector3d c(1e-3, -2e-3, 5e-4);
  Eigen::VectorXd exact(3 * static_cast<int>(n));
  std::vector<char> boundary(n, 0);
  for (std::size_t p = 0; p < n; ++p) {
    const auto x = mesh.x(p);
    exact.segment<3>(3 * static_cast<int>(p)) = c + A * Eigen::Vector3d(x[0], x[1], x[2]);
    const auto q = mesh.ijk(p);
    for (int a = 0; a < 3; ++a) boundary[p] |= (q[static_cast<std::size_t>(a)] == 0 || q[static_cast<std::size_t>(a)] + 1 == mesh.n(a));
  }
  std::vector<int> free_of(3 * n, -1);
  int nf = 0;
  for (std::size_t p = 0; p < n; ++p)
    if (!boundary[p])
      for (int r = 0; r < 3; ++r) free_of[3 * p + static_cast<std::size_t>(r)] = nf++;
  ASSERT_GT(nf, 100);
  std::vector<Eigen::Triplet<double>> ff;
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(nf);
  for (int col = 0; col < K.outerSize(); ++col)
    for (Eigen::SparseMatrix<double>::InnerIterator it(K, col); it; ++it) {
      const int fr = free_of[static_cast<std::size_t>(it.row())], fc = free_of[static_cast<std::size_t>(it.col())];
      if (fr < 0) continue;
      if (fc >= 0) ff.emplace_back(fr, fc, it.value());
      else rhs[fr] -= it.value() * exact[it.col()];
    }
  Eigen::SparseMatrix<double> Kff(nf, nf);
  Kff.setFromTriplets(ff.begin(), ff.end());
  Eigen::SparseLU<Eigen::SparseMatrix<double>> lu(Kff);
  ASSERT_EQ(lu.info(), Eigen::Success);
  const Eigen::VectorXd uf = lu.solve(rhs);
  double err = 0;
  for (std::size_t d = 0; d < 3 * n; ++d)
    if (free_of[d] >= 0) err = std::fmax(err, std::fabs(uf[free_of[d]] - exact[static_cast<int>(d)]));
  EXPECT_LT(err, 1e-12 * exact.cwiseAbs().maxCoeff());
}

TEST(Mesh3d, GradedAxisHasUniformCoreAndReachesTheEnds) {
  std::size_t lo = 0, hi = 0;
  const auto x = mesh3d::graded_axis(0.4, 0.1, 0.3, 0.0025, 1.2, 0.01, lo, hi);
  EXPECT_DOUBLE_EQ(x.front(), 0.0);
  EXPECT_DOUBLE_EQ(x.back(), 0.4);
  EXPECT_EQ(hi - lo, 80u);
  EXPECT_NEAR(x[lo], 0.1, 1e-15);
  EXPECT_NEAR(x[hi], 0.3, 1e-15);
  for (std::size_t i = lo; i < hi; ++i) EXPECT_NEAR(x[i + 1] - x[i], 0.0025, 1e-15);
  for (std::size_t i = 0; i + 1 < x.size(); ++i) {
    EXPECT_GT(x[i + 1] - x[i], 0.0024);
    EXPECT_LT(x[i + 1] - x[i], 0.0101);
  }
  // Grading: spacings grow away from the core, by at most the ratio (scaled to fit).
  for (std::size_t i = hi; i + 2 < x.size(); ++i) EXPECT_GE(x[i + 2] - x[i + 1], x[i + 1] - x[i] - 1e-15);
  EXPECT_LT(x.size(), 81u + 2u * 20u);
  // A core over the whole axis is the uniform grid.
  const auto y = mesh3d::graded_axis(0.1, 0.0, 0.1, 0.0025, 1.2, 0.01, lo, hi);
  EXPECT_EQ(y.size(), 41u);
  EXPECT_EQ(lo, 0u);
  EXPECT_EQ(hi, 40u);
}
