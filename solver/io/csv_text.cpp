#include "io/csv_text.hpp"

#include <charconv>
#include <cstring>

namespace ccmpd::io {

namespace {

// The longest shortest-round-trip double is 24 characters ("-2.2250738585072014e-308"); a node
// index at most 20. A row never exceeds this many characters per number plus the kind.
constexpr std::size_t max_number_chars = 32;

/// Builds each row in a small stack buffer and appends it to one string reserved for the worst
/// case: reserving touches no memory (fresh pages cost ~4.6 s/GiB on the benchmark VM), only the
/// bytes actually written are touched, and no append reallocates.
class Writer {
 public:
  explicit Writer(std::size_t capacity) { out_.reserve(capacity); }
  void text(const char* s) {
    const std::size_t k = std::strlen(s);
    std::memcpy(p_, s, k);
    p_ += k;
  }
  void ch(char c) { *p_++ = c; }
  void number(double v) { p_ = std::to_chars(p_, p_ + max_number_chars, v).ptr; }
  void index(std::size_t i) { p_ = std::to_chars(p_, p_ + max_number_chars, i).ptr; }
  /// Ends a row (or the header): moves it from the row buffer into the text.
  void end_row() {
    *p_++ = '\n';
    out_.append(row_, static_cast<std::size_t>(p_ - row_));
    p_ = row_;
  }
  std::string take() { return std::move(out_); }

 private:
  std::string out_;
  char row_[(2 * 3 + 2) * (max_number_chars + 1) + 16];  // index, 3 coordinates, kind, 3 values
  char* p_ = row_;
};

const char* const axes[] = {"x", "y", "z"};

std::size_t row_bound(int dim) { return (2 * static_cast<std::size_t>(dim) + 2) * (max_number_chars + 1) + 8; }

void header(Writer& w, int dim, const char* value_prefix) {
  w.text("node");
  for (int k = 0; k < dim; ++k) { w.ch(','); w.text(axes[k]); }
  w.text(",kind");
  for (int k = 0; k < dim; ++k) {
    w.ch(',');
    if (dim == 1 && value_prefix[0] == 'F') {
      w.text("F");  // 1D: one force column, "F"
    } else {
      w.text(value_prefix);
      w.text(axes[k]);
    }
  }
  w.end_row();
}

void row(Writer& w, std::size_t i, std::size_t d, const double* x, int kind, const double* v) {
  w.index(i);
  for (std::size_t k = 0; k < d; ++k) { w.ch(','); w.number(x[k]); }
  w.text(kind == 1 ? ",PD" : ",FEM");
  for (std::size_t k = 0; k < d; ++k) { w.ch(','); w.number(v[k]); }
  w.end_row();
}

}  // namespace

std::string reactions_csv(const std::vector<double>& coordinates, const std::vector<int>& kind, const std::vector<double>& reactions, int dim) {
  const auto d = static_cast<std::size_t>(dim);
  const std::size_t n = kind.size();
  Writer w((n + 1) * row_bound(dim));
  header(w, dim, "F_");
  for (std::size_t i = 0; i < n; ++i) row(w, i, d, &coordinates[i * d], kind[i], &reactions[i * d]);
  return w.take();
}

std::string out_of_balance_csv(const std::vector<double>& coordinates, const std::vector<int>& kind, const std::vector<double>& b, int dim) {
  const auto d = static_cast<std::size_t>(dim);
  const std::size_t n = kind.size();
  std::size_t rows = 0;
  auto nonzero = [&](std::size_t i) {
    for (std::size_t k = 0; k < d; ++k)
      if (b[i * d + k] != 0.0) return true;
    return false;
  };
  for (std::size_t i = 0; i < n; ++i) rows += nonzero(i) ? 1 : 0;
  Writer w((rows + 1) * row_bound(dim));
  header(w, dim, "B_");
  for (std::size_t i = 0; i < n; ++i)
    if (nonzero(i)) row(w, i, d, &coordinates[i * d], kind[i], &b[i * d]);
  return w.take();
}

}  // namespace ccmpd::io
