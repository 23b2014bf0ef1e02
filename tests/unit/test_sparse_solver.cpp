// UMFPACK wrapper and the constrained solve on small systems with known solutions.
#include <gtest/gtest.h>

#include <cmath>

#include "linalg/constraints.hpp"
#include "linalg/sparse_solver.hpp"

using namespace ccmpd;

namespace {
CsrMatrix dense_to_csr(const std::vector<std::vector<double>>& A) {
  std::vector<Eigen::Triplet<double>> t;
  for (std::size_t i = 0; i < A.size(); ++i)
    for (std::size_t j = 0; j < A[i].size(); ++j)
      if (A[i][j] != 0.0) t.emplace_back(static_cast<int>(i), static_cast<int>(j), A[i][j]);
  CsrMatrix K(static_cast<Eigen::Index>(A.size()), static_cast<Eigen::Index>(A.size()));
  K.setFromTriplets(t.begin(), t.end());
  K.makeCompressed();
  return K;
}
}  // namespace

TEST(SparseLU, SolvesANonSymmetricSystem) {
  // x = (1, 2, 3): b = A x.
  const CsrMatrix K = dense_to_csr({{4, 1, 0}, {2, 5, 1}, {0, -3, 6}});
  SparseLU lu;
  ASSERT_TRUE(lu.factorize(K));
  auto x = lu.solve({6, 15, 12});
  ASSERT_TRUE(x);
  EXPECT_NEAR((*x)[0], 1.0, 1e-14);
  EXPECT_NEAR((*x)[1], 2.0, 1e-14);
  EXPECT_NEAR((*x)[2], 3.0, 1e-14);
  EXPECT_LT(lu.stats().residual, 1e-15);
  EXPECT_GT(lu.stats().rcond, 0.05);
  EXPECT_LT(lu.stats().rcond, 1.0);
  EXPECT_FALSE(lu.stats().reused_symbolic);
}

TEST(SparseLU, ReusesTheSymbolicAnalysisForTheSamePattern) {
  CsrMatrix K = dense_to_csr({{4, 1, 0}, {2, 5, 1}, {0, -3, 6}});
  SparseLU lu;
  ASSERT_TRUE(lu.factorize(K));
  for (int k = 0; k < K.nonZeros(); ++k) K.valuePtr()[k] *= 2.0;  // same pattern, values doubled
  ASSERT_TRUE(lu.factorize(K));
  EXPECT_TRUE(lu.stats().reused_symbolic);
  auto x = lu.solve({6, 15, 12});
  ASSERT_TRUE(x);
  EXPECT_NEAR((*x)[2], 1.5, 1e-14);
  const CsrMatrix K2 = dense_to_csr({{4, 1, 1}, {2, 5, 1}, {0, -3, 6}});  // pattern changed
  ASSERT_TRUE(lu.factorize(K2));
  EXPECT_FALSE(lu.stats().reused_symbolic);
}

TEST(SparseLU, ReportsASingularMatrix) {
  const CsrMatrix K = dense_to_csr({{1, 2}, {2, 4}});
  SparseLU lu;
  auto f = lu.factorize(K);
  ASSERT_FALSE(f);
  EXPECT_EQ(f.errors().front().kind, ErrorKind::numerical);
}

TEST(SparseLU, GmresNearbyConvergesForALowRankChange) {
  // Tridiagonal K0 (n = 200) and K = K0 + a rank-2 change: GMRES preconditioned by LU(K0)
  // converges in at most rank + 1 = 3 iterations.
  const int n = 200;
  std::vector<Eigen::Triplet<double>> t;
  for (int i = 0; i < n; ++i) {
    t.emplace_back(i, i, 4.0);
    if (i > 0) t.emplace_back(i, i - 1, -1.0);
    if (i + 1 < n) t.emplace_back(i, i + 1, -1.5);
  }
  CsrMatrix K0(n, n);
  K0.setFromTriplets(t.begin(), t.end());
  K0.makeCompressed();
  SparseLU lu;
  ASSERT_TRUE(lu.factorize(K0));
  CsrMatrix K = K0;
  K.coeffRef(50, 50) -= 1.0;
  K.coeffRef(120, 121) += 0.7;
  K.makeCompressed();
  std::vector<double> b(n);
  for (int i = 0; i < n; ++i) b[static_cast<std::size_t>(i)] = std::sin(0.1 * i) + 1.0;
  int it = 0;
  auto x = lu.solve_nearby(K, b, 1e-12, 20, it);
  ASSERT_TRUE(x);
  EXPECT_LE(it, 3);
  EXPECT_LT(relative_residual(K, *x, b), 1e-12);
}

TEST(SparseLU, NamesTheBlasInUse) {
  const std::string blas = blas_in_use();
  EXPECT_NE(blas.find("blas"), std::string::npos) << blas;
}

TEST(Constraints, SpringChainReactionsFromTheUnconstrainedOperator) {
  // Three springs k = 2 in series, nodes 0..3; u_0 = 0, u_3 = 0.3: u = 0, 0.1, 0.2, 0.3,
  // reactions F_0 = -0.2, F_3 = +0.2 (F = K u), zero on the free nodes.
  const double k = 2.0;
  const CsrMatrix K = dense_to_csr({{k, -k, 0, 0}, {-k, 2 * k, -k, 0}, {0, -k, 2 * k, -k}, {0, 0, -k, k}});
  auto sys = reduce(K, {{0, 0.0}, {3, 0.3}});
  ASSERT_TRUE(sys);
  EXPECT_EQ(sys->free_dofs.size(), 2u);
  SparseLU lu;
  ASSERT_TRUE(lu.factorize(sys->Kff));
  auto uf = lu.solve(reduced_rhs(*sys, 1.0));
  ASSERT_TRUE(uf);
  const auto u = expand(*sys, *uf, 1.0, 4);
  EXPECT_NEAR(u[1], 0.1, 1e-15);
  EXPECT_NEAR(u[2], 0.2, 1e-15);
  const auto F = apply_operator(K, u);
  EXPECT_NEAR(F[0], -0.2, 1e-14);
  EXPECT_NEAR(F[3], 0.2, 1e-14);
  EXPECT_NEAR(F[1], 0.0, 1e-14);
  // Scaling the prescribed values scales the solution (linearity used between bond breaks).
  auto uf2 = lu.solve(reduced_rhs(*sys, 3.0));
  ASSERT_TRUE(uf2);
  EXPECT_NEAR((*uf2)[0], 0.3, 1e-14);
  auto twice = reduce(K, {{0, 0.0}, {0, 1.0}});
  EXPECT_FALSE(twice);
}

TEST(Constraints, NodeSets) {
  const auto g = UniformGrid::make(2, {2.0, 1.0}, 0.5);  // 5 x 3 nodes
  EXPECT_EQ(nearest_node(g, 1.9, 0.6), g.index(4, 1));
  EXPECT_EQ(nearest_node(g, -3.0, 9.0), g.index(0, 2));
  EXPECT_EQ(nodes_in_box(g, {0.0, 0.0}, {0.5, 1.0}).size(), 6u);
}

TEST(SparseLU, BlockSolveWithTheExtractedFactorsMatchesUmfpackSolves) {
  // A non-symmetric sparse matrix with rows of very different scales (UMFPACK scales rows and
  // permutes both ways): block solves of 5 columns in a row-major array of leading dimension 8.
  const int n = 200;
  std::vector<Eigen::Triplet<double>> t;
  for (int i = 0; i < n; ++i) {
    const double scale = std::pow(10.0, (i % 7) - 3);
    t.emplace_back(i, i, scale * (6.0 + std::sin(i)));
    t.emplace_back(i, (i + 1) % n, scale * std::cos(3.0 * i));
    t.emplace_back(i, (i * 17 + 5) % n, scale * 0.7);
    if (i > 2) t.emplace_back(i, i - 3, -scale * 1.3);
  }
  CsrMatrix K(n, n);
  K.setFromTriplets(t.begin(), t.end());
  K.makeCompressed();
  SparseLU lu;
  ASSERT_TRUE(lu.factorize(K));
  const std::size_t ld = 8, m = 5;
  std::vector<double> X(static_cast<std::size_t>(n) * ld, -99.0), B(X);
  for (int i = 0; i < n; ++i)
    for (std::size_t c = 0; c < m; ++c) X[static_cast<std::size_t>(i) * ld + c] = std::sin(1.0 + i * (c + 1));
  B = X;
  ASSERT_TRUE(lu.apply_inverse_block(X.data(), ld, m));
  EXPECT_GT(lu.factor_entries(), static_cast<std::size_t>(3 * n));
  for (std::size_t c = 0; c < m; ++c) {
    std::vector<double> b(n), x(n);
    for (int i = 0; i < n; ++i) b[static_cast<std::size_t>(i)] = B[static_cast<std::size_t>(i) * ld + c];
    ASSERT_TRUE(lu.apply_inverse(b.data(), x.data()));
    double worst = 0, big = 0;
    for (int i = 0; i < n; ++i) {
      worst = std::max(worst, std::fabs(X[static_cast<std::size_t>(i) * ld + c] - x[static_cast<std::size_t>(i)]));
      big = std::max(big, std::fabs(x[static_cast<std::size_t>(i)]));
    }
    EXPECT_LT(worst, 1e-12 * big) << "column " << c;
    EXPECT_LT(relative_residual(K, x, b), 1e-9);  // rows scaled over 1e6: the residual floor is higher
  }
  // Columns outside 0..m-1 are left alone.
  for (int i = 0; i < n; ++i) EXPECT_EQ(X[static_cast<std::size_t>(i) * ld + 6], -99.0);
}
