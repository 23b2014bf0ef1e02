// A row of K gathered block by block: BlockRowAccumulator against sort_and_merge_blocks.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <random>
#include <vector>

#include "linalg/block_row.hpp"

namespace {

struct Entry {
  std::size_t q;
  std::array<double, 9> b;
};

// n emitted blocks onto `nodes` distinct column nodes (spread over [0, span)), in random order.
std::vector<Entry> emitted(std::size_t n, std::size_t nodes, std::size_t span, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::vector<std::size_t> cols(nodes);
  for (std::size_t k = 0; k < nodes; ++k) cols[k] = (k * 7919 + seed) % span;
  std::uniform_int_distribution<std::size_t> pick(0, nodes - 1);
  std::uniform_real_distribution<double> value(-1.0, 1.0);
  std::vector<Entry> out(n);
  for (auto& e : out) {
    e.q = cols[pick(rng)];
    for (auto& v : e.b) v = value(rng);
  }
  return out;
}

}  // namespace

TEST(BlockRow, TheAccumulatorGivesTheSortedMergedRow) {
  // A FEM-sized row (27 nodes: no growth) and PD-sized ones (900 and 5000 nodes: the table grows
  // from 64 places several times), column nodes up to a 183k-node model's.
  for (const auto& [n, nodes] : {std::pair<std::size_t, std::size_t>{216, 27}, {15000, 900}, {40000, 5000}}) {
    const auto blocks = emitted(n, nodes, 183229, static_cast<unsigned>(n));
    std::vector<Entry> sorted = blocks;
    ccmpd::sort_and_merge_blocks(sorted);
    std::vector<Entry> row(3);  // whatever it held is replaced
    ccmpd::BlockRowAccumulator<Entry> acc(row);
    for (const auto& e : blocks) acc.add(e.q, e.b);
    acc.finish();
    ASSERT_EQ(row.size(), sorted.size()) << n;
    ASSERT_LE(row.size(), nodes);
    for (std::size_t k = 0; k < row.size(); ++k) {
      ASSERT_EQ(row[k].q, sorted[k].q) << n << " " << k;
      if (k > 0) ASSERT_LT(row[k - 1].q, row[k].q);
      for (std::size_t t = 0; t < 9; ++t)  // the same sums, added in another order
        ASSERT_NEAR(row[k].b[t], sorted[k].b[t], 1e-12 * (1.0 + std::abs(sorted[k].b[t]))) << n << " " << k;
    }
  }
}

TEST(BlockRow, BlocksOfOneNodeAreSummedInTheOrderEmitted) {
  std::vector<Entry> row;
  ccmpd::BlockRowAccumulator<Entry> acc(row);
  std::array<double, 9> big{}, small{};
  big.fill(1e16);
  small.fill(1.0);
  acc.add(5, big);
  acc.add(2, small);
  acc.add(5, small);
  big.fill(-1e16);
  acc.add(5, big);
  acc.finish();
  ASSERT_EQ(row.size(), 2u);
  EXPECT_EQ(row[0].q, 2u);
  EXPECT_EQ(row[1].q, 5u);
  EXPECT_EQ(row[0].b[0], 1.0);
  EXPECT_EQ(row[1].b[0], 0.0);  // (1e16 + 1) - 1e16 in double: the 1 is lost
}
