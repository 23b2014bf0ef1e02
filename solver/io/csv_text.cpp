#include "io/csv_text.hpp"

#include <charconv>
#include <cstring>

namespace ccmpd::io {

namespace {

// The longest shortest-round-trip double is 24 characters ("-2.2250738585072014e-308"); a node
// index at most 20. A row never exceeds this many characters per number plus the kind.
constexpr std::size_t max_number_chars = 32;

/// Appends into a buffer reserved for the worst case, so no check per character.
class Writer {
 public:
  explicit Writer(std::size_t capacity) { buf_.resize(capacity); p_ = buf_.data(); }
  void text(const char* s) {
    const std::size_t k = std::strlen(s);
    std::memcpy(p_, s, k);
    p_ += k;
  }
  void ch(char c) { *p_++ = c; }
  void number(double v) { p_ = std::to_chars(p_, p_ + max_number_chars, v).ptr; }
  void index(std::size_t i) { p_ = std::to_chars(p_, p_ + max_number_chars, i).ptr; }
  std::string take() {
    buf_.resize(static_cast<std::size_t>(p_ - buf_.data()));
    return std::move(buf_);
  }

 private:
  std::string buf_;
  char* p_ = nullptr;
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
  w.ch('\n');
}

void row(Writer& w, std::size_t i, std::size_t d, const double* x, int kind, const double* v) {
  w.index(i);
  for (std::size_t k = 0; k < d; ++k) { w.ch(','); w.number(x[k]); }
  w.text(kind == 1 ? ",PD" : ",FEM");
  for (std::size_t k = 0; k < d; ++k) { w.ch(','); w.number(v[k]); }
  w.ch('\n');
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
