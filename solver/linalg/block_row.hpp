#pragma once
// A node's row of K as dim x dim blocks: what the row visitors of the 2D and 3D models emit and the
// CSR writers consume.
#include <algorithm>
#include <iterator>
#include <vector>

namespace ccmpd {

/// Sorts the blocks of one row by column node `q` and sums the blocks of equal q (an element and
/// a bond, or several elements, reaching the same node). Entry: { q; b[] } with b a fixed-size
/// array of doubles.
template <class Entry>
void sort_and_merge_blocks(std::vector<Entry>& row) {
  std::sort(row.begin(), row.end(), [](const Entry& a, const Entry& b) { return a.q < b.q; });
  std::size_t out = 0;
  for (std::size_t k = 0; k < row.size(); ++k) {
    if (out > 0 && row[out - 1].q == row[k].q) {
      for (std::size_t t = 0; t < std::size(row[k].b); ++t) row[out - 1].b[t] += row[k].b[t];
    } else {
      row[out++] = row[k];
    }
  }
  row.resize(out);
}

}  // namespace ccmpd
