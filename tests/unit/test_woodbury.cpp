// Woodbury row update of a factorized sparse matrix against a fresh factorization of the changed one.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "linalg/sparse_solver.hpp"
#include "linalg/woodbury.hpp"

using namespace ccmpd;

namespace {
using Dense = Eigen::MatrixXd;

// A non-symmetric, diagonally dominant sparse matrix: a 1D 5-point band plus random far entries.
Dense base_matrix(int n, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Dense A = Dense::Zero(n, n);
  for (int i = 0; i < n; ++i) {
    for (int d : {-2, -1, 1, 2})
      if (i + d >= 0 && i + d < n) A(i, i + d) = u(rng);
    A(i, (i * 37 + 11) % n) += u(rng);
    A(i, i) = 8.0 + u(rng);
  }
  return A;
}

CsrMatrix to_csr(const Dense& A) {
  CsrMatrix K = A.sparseView();
  K.makeCompressed();
  return K;
}

SparseRow row_delta(const Dense& A, const Dense& A0, int i) {
  SparseRow d;
  for (int j = 0; j < A.cols(); ++j)
    if (A(i, j) != A0(i, j)) {
      d.cols.push_back(j);
      d.vals.push_back(A(i, j) - A0(i, j));
    }
  return d;
}

std::vector<double> fresh_solve(const Dense& A, const std::vector<double>& b) {
  const CsrMatrix K = to_csr(A);
  SparseLU lu;
  EXPECT_TRUE(lu.factorize(K));
  auto x = lu.solve(b);
  EXPECT_TRUE(x);
  return *x;
}

// A0 (dense, for references), its CSR and LU: what every test starts from.
struct Factorized {
  Dense A0;
  CsrMatrix K0;
  SparseLU lu;
  Factorized(int n, unsigned seed) {
    std::mt19937 rng(seed);
    A0 = base_matrix(n, rng);
    K0 = to_csr(A0);
    EXPECT_TRUE(lu.factorize(K0));
  }
};

double max_rel_diff(const std::vector<double>& a, const std::vector<double>& b) {
  double d = 0, s = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    d = std::max(d, std::fabs(a[i] - b[i]));
    s = std::max(s, std::fabs(b[i]));
  }
  return d / s;
}
}  // namespace

TEST(Woodbury, ChangedRowsSolveLikeAFreshFactorization) {
  const int n = 400;
  Factorized f(n, 7);
  const Dense& A0 = f.A0;
  WoodburyRowUpdate upd(f.lu, f.K0, 64);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<double> b(n);
  for (auto& v : b) v = u(rng);

  // 30 rows change, some with a new pattern (entries far from the band), some only in value.
  Dense A = A0;
  for (int k = 0; k < 30; ++k) {
    const int i = (k * 13 + 5) % n;
    A(i, i) *= 1.5;
    A(i, (i + 100) % n) = 2.0 * u(rng);
    if (k % 3 == 0) A(i, (i + 1) % n) = 0.0;
    ASSERT_TRUE(upd.set_row(i, row_delta(A, A0, i)));
  }
  EXPECT_EQ(upd.rank(), 30u);
  auto x = upd.solve(b, 1e-13);
  ASSERT_TRUE(x) << format_errors(x.errors());
  const auto ref = fresh_solve(A, b);
  EXPECT_LT(max_rel_diff(*x, ref), 1e-12);
  EXPECT_LT(upd.stats().residual, 1e-13);
  EXPECT_EQ(upd.stats().columns, 30);
  // A x from the update's own rows equals the changed matrix times x.
  const auto Ax = upd.multiply(*x);
  Eigen::Map<const Eigen::VectorXd> X(x->data(), n);
  const Eigen::VectorXd Ax_ref = A * X;
  for (int i = 0; i < n; ++i) EXPECT_NEAR(Ax[static_cast<std::size_t>(i)], Ax_ref[i], 1e-12);

  // The same rows change again (replacing the deltas) and one reverts to A0: no new columns.
  for (int k = 0; k < 30; ++k) {
    const int i = (k * 13 + 5) % n;
    if (k == 4) {
      A.row(i) = A0.row(i);
    } else {
      A(i, (i + 200) % n) = u(rng);
    }
    ASSERT_TRUE(upd.set_row(i, row_delta(A, A0, i)));
  }
  auto x2 = upd.solve(b, 1e-13);
  ASSERT_TRUE(x2);
  EXPECT_LT(max_rel_diff(*x2, fresh_solve(A, b)), 1e-12);
  EXPECT_EQ(upd.stats().columns, 30);
  EXPECT_GT(max_rel_diff(*x2, *x), 1e-6);  // the second change mattered
}

TEST(Woodbury, RefusesRowsBeyondItsRank) {
  Factorized f(50, 3);
  WoodburyRowUpdate upd(f.lu, f.K0, 2);
  SparseRow d{{0}, {1.0}};
  EXPECT_TRUE(upd.set_row(3, d));
  EXPECT_TRUE(upd.set_row(9, d));
  EXPECT_TRUE(upd.set_row(3, d));   // a row already in R
  EXPECT_TRUE(upd.set_row(11, {}));  // equal to A0's row: adds nothing
  EXPECT_FALSE(upd.set_row(20, d));
  EXPECT_EQ(upd.rank(), 2u);
  EXPECT_TRUE(upd.has_row(9));
  EXPECT_FALSE(upd.has_row(20));
}

TEST(Woodbury, ReportsASingularChangedMatrix) {
  const int n = 60;
  Factorized f(n, 5);
  const Dense& A0 = f.A0;
  WoodburyRowUpdate upd(f.lu, f.K0, 8);
  Dense A = A0;
  A.row(10) = A0.row(20);  // two equal rows
  ASSERT_TRUE(upd.set_row(10, row_delta(A, A0, 10)));
  std::vector<double> b(n);
  for (int i = 0; i < n; ++i) b[static_cast<std::size_t>(i)] = 1.0 + 0.1 * i;  // rows 10 and 20 disagree: no solution
  auto x = upd.solve(b, 1e-12);
  ASSERT_FALSE(x);
  EXPECT_EQ(x.errors().front().kind, ErrorKind::numerical);
  EXPECT_NE(x.errors().front().reason.find("singular"), std::string::npos) << x.errors().front().reason;
  EXPECT_LT(upd.stats().capacitance_rcond, 1e-12);
}
