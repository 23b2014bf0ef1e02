// split_by_weight: the distributed backend's node ranges at equal shares of the non-zeros.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <vector>

#include "fracture/rank_split.hpp"

using ccmpd::fracture::largest_share;
using ccmpd::fracture::split_by_weight;

TEST(RankSplit, EqualWeightsGiveEqualCounts) {
  EXPECT_EQ(split_by_weight(std::vector<double>(10, 3.0), 2), (std::vector<std::size_t>{0, 5, 10}));
  EXPECT_EQ(split_by_weight(std::vector<double>(9, 1.0), 3), (std::vector<std::size_t>{0, 3, 6, 9}));
}

// Six FEM nodes of weight 1 then four PD nodes of weight 10 (46 in all): an equal count puts 41 on
// the second rank (share 1.78); by weight the bound falls after the second PD node: 26 against 20.
TEST(RankSplit, HeavyNodesAtTheEndMoveTheBoundTowardThem) {
  const std::vector<double> w = {1, 1, 1, 1, 1, 1, 10, 10, 10, 10};
  const auto b = split_by_weight(w, 2);
  EXPECT_EQ(b, (std::vector<std::size_t>{0, 8, 10}));
  EXPECT_NEAR(largest_share({26, 20}), 26.0 * 2 / 46, 1e-15);
  EXPECT_NEAR(largest_share({5, 41}), 41.0 * 2 / 46, 1e-15);
}

TEST(RankSplit, EveryRankKeepsANode) {
  EXPECT_EQ(split_by_weight({100, 0, 0, 0}, 4), (std::vector<std::size_t>{0, 1, 2, 3, 4}));
  EXPECT_EQ(split_by_weight({0, 0, 0, 100}, 2), (std::vector<std::size_t>{0, 3, 4}));
}

TEST(RankSplit, EachLoadIsWithinTheLargestWeightOfTheMean) {
  std::mt19937 gen(7);
  std::uniform_real_distribution<double> fem(20, 30), pd(200, 400);
  for (std::size_t ranks : {2u, 3u, 4u}) {
    std::vector<double> w;
    for (int i = 0; i < 900; ++i) w.push_back(fem(gen));
    for (int i = 0; i < 100; ++i) w.push_back(pd(gen));  // the PD zone at the end of the numbering
    const auto b = split_by_weight(w, ranks);
    ASSERT_EQ(b.size(), ranks + 1);
    double total = 0;
    for (double x : w) total += x;
    const double biggest = *std::max_element(w.begin(), w.end());
    std::vector<double> load;
    for (std::size_t r = 0; r < ranks; ++r) {
      ASSERT_LT(b[r], b[r + 1]);
      double l = 0;
      for (std::size_t p = b[r]; p < b[r + 1]; ++p) l += w[p];
      EXPECT_LE(std::abs(l - total / static_cast<double>(ranks)), biggest) << ranks << " ranks, rank " << r;
      load.push_back(l);
    }
    EXPECT_LT(largest_share(load), 1.0 + static_cast<double>(ranks) * biggest / total);
  }
  EXPECT_EQ(largest_share({0, 0}), 1.0);
}
