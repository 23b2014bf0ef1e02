// Products with repeated 3x3 block rows (linalg/repeated_block_rows.hpp) against the plain block
// CSR product.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "linalg/repeated_block_rows.hpp"

namespace {

/// A 1D chain of n block rows with the stencil {-1, 0, +1}: interior rows carry the same blocks,
/// the two end rows their own (two blocks), and the rows in `odd` values of their own.
struct Chain {
  int n;
  std::vector<int> ia{0}, ja;
  std::vector<double> a;
};

Chain chain(int n, const std::vector<int>& odd) {
  Chain c{n, {0}, {}, {}};
  for (int i = 0; i < n; ++i) {
    const bool own = std::find(odd.begin(), odd.end(), i) != odd.end();
    for (int o = -1; o <= 1; ++o) {
      const int j = i + o;
      if (j < 0 || j >= n) continue;
      c.ja.push_back(j);
      for (int e = 0; e < 9; ++e) c.a.push_back(0.25 * (e + 1) + 1.5 * o + (own ? 0.001 * (i + 1) : 0.0));
    }
    c.ia.push_back(static_cast<int>(c.ja.size()));
  }
  return c;
}

std::vector<double> plain_product(const Chain& c, const std::vector<double>& x) {
  std::vector<double> y(3 * static_cast<std::size_t>(c.n), 0.0);
  for (int i = 0; i < c.n; ++i)
    for (int t = c.ia[i]; t < c.ia[i + 1]; ++t)
      for (int r = 0; r < 3; ++r)
        for (int col = 0; col < 3; ++col) y[3 * i + r] += c.a[9 * t + 3 * col + r] * x[3 * c.ja[t] + col];
  return y;
}

std::vector<double> random_vector(std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> v(-1.0, 1.0);
  std::vector<double> x(n);
  for (auto& e : x) e = v(rng);
  return x;
}

/// rep's product against the plain one, for a random x of `columns` block columns.
void expect_plain_product(const ccmpd::RepeatedBlockRows& rep, const Chain& c, int columns, unsigned seed) {
  const auto x = random_vector(3 * static_cast<std::size_t>(columns), seed);
  std::vector<double> y(3 * static_cast<std::size_t>(c.n), 0.0);
  rep.multiply(c.ia.data(), c.ja.data(), c.a.data(), x.data(), y.data());
  const auto ref = plain_product(c, x);
  for (std::size_t k = 0; k < y.size(); ++k) EXPECT_NEAR(y[k], ref[k], 1e-13 * (1.0 + std::fabs(ref[k]))) << k;
}

}  // namespace

TEST(RepeatedBlockRows, SharedRowsGiveThePlainProduct) {
  const Chain c = chain(50, {7, 30});
  ccmpd::RepeatedBlockRows rep;
  rep.build(c.n, 0, c.n, c.ia.data(), c.ja.data(), c.a.data());
  // 46 interior rows share one kind; the two end rows differ from each other (other offsets) and
  // rows 7 and 30 hold values of their own: 4 rows read from the CSR.
  EXPECT_EQ(rep.kinds(), 1u);
  EXPECT_EQ(rep.shared_rows(), 46u);
  expect_plain_product(rep, c, 50, 1);
}

TEST(RepeatedBlockRows, AForgottenRowIsReadFromTheCsrWithItsNewValues) {
  Chain c = chain(20, {});
  ccmpd::RepeatedBlockRows rep;
  rep.build(c.n, 0, c.n, c.ia.data(), c.ja.data(), c.a.data());
  EXPECT_EQ(rep.shared_rows(), 18u);
  // A break writes new values into row 9 (a vanished block as explicit zeros).
  for (int t = c.ia[9]; t < c.ia[10]; ++t)
    for (int e = 0; e < 9; ++e) c.a[9 * t + e] = c.ja[t] == 10 ? 0.0 : 2.0 * c.a[9 * t + e];
  const auto x = random_vector(3 * 20, 2);
  std::vector<double> y(3 * 20, 0.0);
  const auto ref = plain_product(c, x);
  // Still read from its kind, row 9 gives the old numbers; forgotten, the new ones.
  rep.multiply(c.ia.data(), c.ja.data(), c.a.data(), x.data(), y.data());
  EXPECT_GT(std::fabs(y[27] - ref[27]), 1e-3);
  rep.forget(9);
  EXPECT_EQ(rep.shared_rows(), 17u);
  expect_plain_product(rep, c, 20, 2);
}

TEST(RepeatedBlockRows, RowsReachingPastTheColumnsStayOutOfTheKinds) {
  // Columns shifted by first_column (an owned block whose row i sits at column i + 5): the last
  // rows reach past `columns` and are read from the CSR.
  Chain c = chain(12, {});
  for (int& j : c.ja) j += 5;
  ccmpd::RepeatedBlockRows rep;
  rep.build(c.n, 5, 15, c.ia.data(), c.ja.data(), c.a.data());
  // Rows 1 .. 8 share a kind (row 9 reaches column 15, row 10 column 16, row 11 is an end row).
  EXPECT_EQ(rep.shared_rows(), 8u);
  expect_plain_product(rep, c, 17, 3);
}

TEST(RepeatedBlockRows, ARecheckedRowKeepsItsKindOnlyWithTheSameNumbers) {
  Chain c = chain(20, {});
  ccmpd::RepeatedBlockRows rep;
  rep.build(c.n, 0, c.n, c.ia.data(), c.ja.data(), c.a.data());
  // Rows 4 and 5 are written over, row 5 with new values (a broken bond's block as zeros).
  for (int t = c.ia[5]; t < c.ia[6]; ++t)
    if (c.ja[t] == 6)
      for (int e = 0; e < 9; ++e) c.a[9 * t + e] = 0.0;
  rep.recheck(4, c.ia.data(), c.ja.data(), c.a.data());
  rep.recheck(5, c.ia.data(), c.ja.data(), c.a.data());
  EXPECT_EQ(rep.shared_rows(), 17u);
  expect_plain_product(rep, c, 20, 4);
}
