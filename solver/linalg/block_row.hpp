#pragma once
// A node's row of K as dim x dim blocks: what the row visitors of the 2D and 3D models emit and the
// CSR writers consume.
#include <algorithm>
#include <cstddef>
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

/// Gathers one row's blocks by column node as they are emitted: a node's first block takes a place
/// in `row`, later ones are added into it (an open-addressing table of the row's nodes finds the
/// place), and finish() sorts the summed blocks by q. The same row as sort_and_merge_blocks, without
/// storing and sorting every emitted block: a PD row of the 3D state-based model emits about 15,000
/// blocks onto about 900 nodes (a bond's theta terms reach the whole family of each end), and
/// sorting them was 40 % of a coarse Brokenshire crack run. Blocks of one node are summed in the
/// order they are emitted.
template <class Entry>
class BlockRowAccumulator {
 public:
  explicit BlockRowAccumulator(std::vector<Entry>& row) : row_(row) {
    row_.clear();
    table_.assign(kFirstSize, -1);
  }

  template <class Block>
  void add(std::size_t q, const Block& b) {
    std::size_t h = slot_of(q);
    if (table_[h] < 0) {
      table_[h] = static_cast<long long>(row_.size());
      Entry e;
      e.q = q;
      std::copy(std::begin(b), std::end(b), std::begin(e.b));
      row_.push_back(e);
      if (2 * row_.size() > table_.size()) grow();
      return;
    }
    auto& into = row_[static_cast<std::size_t>(table_[h])].b;
    for (std::size_t t = 0; t < std::size(into); ++t) into[t] += b[t];
  }

  void finish() {
    std::sort(row_.begin(), row_.end(), [](const Entry& a, const Entry& b) { return a.q < b.q; });
  }

 private:
  static constexpr std::size_t kFirstSize = 64;  // a power of 2 above twice a FEM row's 27 nodes; a PD row grows it
  std::vector<Entry>& row_;
  std::vector<long long> table_;  // index into row_, -1: empty

  // The table's place for q: q's own place if taken, else the first empty one (linear probing).
  std::size_t slot_of(std::size_t q) const {
    const std::size_t mask = table_.size() - 1;
    std::size_t h = (q * 0x9E3779B97F4A7C15ull) >> 20 & mask;
    while (table_[h] >= 0 && row_[static_cast<std::size_t>(table_[h])].q != q) h = (h + 1) & mask;
    return h;
  }
  void grow() {
    table_.assign(2 * table_.size(), -1);
    for (std::size_t k = 0; k < row_.size(); ++k) table_[slot_of(row_[k].q)] = static_cast<long long>(k);
  }
};

}  // namespace ccmpd
