#pragma once
// Where the distributed backend splits the nodes over its ranks: contiguous node ranges with equal
// shares of the rows' non-zeros, not equal counts of nodes (a PD node's rows hold many times the
// non-zeros of a FEM node's, and the PD zone sits together in the node numbering).
#include <algorithm>
#include <cstddef>
#include <vector>

namespace ccmpd::fracture {

/// Bounds b (ranks + 1 of them, b[0] = 0, b[ranks] = weight.size()) such that rank r owns the nodes
/// [b[r], b[r+1]): rank r starts after the node at which r/ranks of the total weight is reached, so
/// each rank's weight differs from the mean by at most the largest single weight. Every rank keeps
/// at least one node where there are as many nodes as ranks.
inline std::vector<std::size_t> split_by_weight(const std::vector<double>& weight, std::size_t ranks) {
  const std::size_t n = weight.size();
  std::vector<std::size_t> bounds(ranks + 1, n);
  bounds[0] = 0;
  double total = 0.0;
  for (double w : weight) total += w;
  double sum = 0.0;
  std::size_t r = 1;
  for (std::size_t p = 0; p < n && r < ranks; ++p) {
    sum += weight[p];
    while (r < ranks && sum >= total * static_cast<double>(r) / static_cast<double>(ranks)) bounds[r++] = p + 1;
  }
  for (std::size_t k = 1; k < ranks; ++k) bounds[k] = std::min(std::max(bounds[k], bounds[k - 1] + 1), n > ranks - k ? n - (ranks - k) : n);
  return bounds;
}

/// The largest of the loads over their mean (1: balanced; 1 for no load at all).
inline double largest_share(const std::vector<double>& load) {
  double total = 0.0, largest = 0.0;
  for (double l : load) {
    total += l;
    largest = std::max(largest, l);
  }
  return total > 0.0 ? largest * static_cast<double>(load.size()) / total : 1.0;
}

}  // namespace ccmpd::fracture
