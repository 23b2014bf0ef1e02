#include "linalg/repeated_block_rows.hpp"

#include <cstdint>
#include <cstring>
#include <unordered_map>

namespace ccmpd {

namespace {

std::uint64_t mix(std::uint64_t h, std::uint64_t v) {
  h ^= v + 0x9e3779b97f4a7c15ULL + (h << 6) + (h >> 2);
  return h;
}

/// Row i's offsets and values as one hash (equal rows hash equal).
std::uint64_t row_hash(int i, int first_column, const int* ia, const int* ja, const double* a) {
  std::uint64_t h = static_cast<std::uint64_t>(ia[i + 1] - ia[i]);
  for (int k = ia[i]; k < ia[i + 1]; ++k) {
    h = mix(h, static_cast<std::uint64_t>(static_cast<std::int64_t>(ja[k] - (first_column + i))));
    for (int e = 0; e < 9; ++e) {
      std::uint64_t bits = 0;
      std::memcpy(&bits, a + 9 * static_cast<std::ptrdiff_t>(k) + e, sizeof bits);
      h = mix(h, bits);
    }
  }
  return h;
}

bool same_row(int i, int j, int first_column, const int* ia, const int* ja, const double* a) {
  const int n = ia[i + 1] - ia[i];
  if (n != ia[j + 1] - ia[j]) return false;
  for (int t = 0; t < n; ++t)
    if (ja[ia[i] + t] - (first_column + i) != ja[ia[j] + t] - (first_column + j)) return false;
  return std::memcmp(a + 9 * static_cast<std::ptrdiff_t>(ia[i]), a + 9 * static_cast<std::ptrdiff_t>(ia[j]),
                     9 * static_cast<std::size_t>(n) * sizeof(double)) == 0;
}

// The product's loop, compiled twice where GCC can: for x86-64 as Debian builds it and for CPUs
// with AVX2 and FMA (picked at load time). The fused multiply-adds change the last bits only.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
__attribute__((target_clones("arch=haswell", "default")))
#endif
void multiply_rows(int m, int first_column, const int* kind, const int* start, const int* offset, const double* value, const int* ia,
                   const int* ja, const double* a, const double* x, double* y) {
  for (int i = 0; i < m; ++i) {
    double s0 = 0.0, s1 = 0.0, s2 = 0.0;
    const int k = kind[i];
    if (k >= 0) {
      const double* xi = x + 3 * static_cast<std::ptrdiff_t>(first_column + i);
      const double* v = value + 9 * static_cast<std::ptrdiff_t>(start[k]);
      const int* off = offset + start[k];
      const int n = start[k + 1] - start[k];
      for (int t = 0; t < n; ++t, v += 9) {
        const double* xx = xi + 3 * static_cast<std::ptrdiff_t>(off[t]);
        s0 += v[0] * xx[0] + v[3] * xx[1] + v[6] * xx[2];
        s1 += v[1] * xx[0] + v[4] * xx[1] + v[7] * xx[2];
        s2 += v[2] * xx[0] + v[5] * xx[1] + v[8] * xx[2];
      }
    } else {
      const double* v = a + 9 * static_cast<std::ptrdiff_t>(ia[i]);
      for (int t = ia[i]; t < ia[i + 1]; ++t, v += 9) {
        const double* xx = x + 3 * static_cast<std::ptrdiff_t>(ja[t]);
        s0 += v[0] * xx[0] + v[3] * xx[1] + v[6] * xx[2];
        s1 += v[1] * xx[0] + v[4] * xx[1] + v[7] * xx[2];
        s2 += v[2] * xx[0] + v[5] * xx[1] + v[8] * xx[2];
      }
    }
    y[3 * i] = s0;
    y[3 * i + 1] = s1;
    y[3 * i + 2] = s2;
  }
}

}  // namespace

void RepeatedBlockRows::build(int m, int first_column, int columns, const int* ia, const int* ja, const double* a) {
  first_column_ = first_column;
  kind_.assign(static_cast<std::size_t>(m), -1);
  start_.clear();
  offset_.clear();
  value_.clear();
  shared_ = 0;
  // The first row of each distinct content, and how many rows have it.
  std::unordered_map<std::uint64_t, std::vector<int>> firsts;
  std::vector<int> first_of(static_cast<std::size_t>(m), -1), count(static_cast<std::size_t>(m), 0);
  for (int i = 0; i < m; ++i) {
    if (ia[i + 1] == ia[i] || ja[ia[i]] < 0 || ja[ia[i + 1] - 1] >= columns) continue;
    auto& list = firsts[row_hash(i, first_column, ia, ja, a)];
    int f = -1;
    for (int r : list)
      if (same_row(r, i, first_column, ia, ja, a)) {
        f = r;
        break;
      }
    if (f < 0) {
      list.push_back(i);
      f = i;
    }
    first_of[static_cast<std::size_t>(i)] = f;
    ++count[static_cast<std::size_t>(f)];
  }
  // A content two rows or more share becomes a kind.
  std::vector<int> kind_of_first(static_cast<std::size_t>(m), -1);
  start_.push_back(0);
  for (int i = 0; i < m; ++i) {
    const int f = first_of[static_cast<std::size_t>(i)];
    if (f < 0 || count[static_cast<std::size_t>(f)] < 2) continue;
    int& k = kind_of_first[static_cast<std::size_t>(f)];
    if (k < 0) {
      k = static_cast<int>(start_.size()) - 1;
      for (int t = ia[f]; t < ia[f + 1]; ++t) {
        offset_.push_back(ja[t] - (first_column + f));
        value_.insert(value_.end(), a + 9 * static_cast<std::ptrdiff_t>(t), a + 9 * static_cast<std::ptrdiff_t>(t + 1));
      }
      start_.push_back(static_cast<int>(offset_.size()));
    }
    kind_[static_cast<std::size_t>(i)] = k;
    ++shared_;
  }
}

void RepeatedBlockRows::forget(int i) {
  int& k = kind_[static_cast<std::size_t>(i)];
  if (k >= 0) --shared_;
  k = -1;
}

void RepeatedBlockRows::recheck(int i, const int* ia, const int* ja, const double* a) {
  const int k = kind_[static_cast<std::size_t>(i)];
  if (k < 0) return;
  const int n = start_[static_cast<std::size_t>(k) + 1] - start_[static_cast<std::size_t>(k)];
  bool same = ia[i + 1] - ia[i] == n;
  for (int t = 0; same && t < n; ++t) same = ja[ia[i] + t] - (first_column_ + i) == offset_[static_cast<std::size_t>(start_[static_cast<std::size_t>(k)] + t)];
  if (same)
    same = std::memcmp(a + 9 * static_cast<std::ptrdiff_t>(ia[i]), value_.data() + 9 * static_cast<std::ptrdiff_t>(start_[static_cast<std::size_t>(k)]),
                       9 * static_cast<std::size_t>(n) * sizeof(double)) == 0;
  if (!same) forget(i);
}

void RepeatedBlockRows::multiply(const int* ia, const int* ja, const double* a, const double* x, double* y) const {
  multiply_rows(static_cast<int>(kind_.size()), first_column_, kind_.data(), start_.data(), offset_.data(), value_.data(), ia, ja, a, x, y);
}

}  // namespace ccmpd
