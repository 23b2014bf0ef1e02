#include "linalg/woodbury.hpp"

#include <chrono>
#include <cmath>

#include "core/elapsed.hpp"

namespace ccmpd {

namespace {
double dot(const SparseRow& r, const double* x) {
  double s = 0.0;
  for (std::size_t t = 0; t < r.cols.size(); ++t) s += r.vals[t] * x[r.cols[t]];
  return s;
}
double norm2(const std::vector<double>& v) {
  double s = 0.0;
  for (double a : v) s += a * a;
  return std::sqrt(s);
}
}  // namespace

void SparseLUBase::multiply(const double* x, double* y) const {
  Eigen::Map<const Eigen::VectorXd> X(x, A0_.cols());
  Eigen::Map<Eigen::VectorXd>(y, A0_.rows()) = A0_ * X;
}

WoodburyRowUpdate::WoodburyRowUpdate(SparseLU& lu, const CsrMatrix& A0, std::size_t max_rank)
    : own_(std::make_unique<SparseLUBase>(lu, A0)), base_(*own_), n_(base_.size()), max_rank_(max_rank),
      W_(new double[n_ * (max_rank == 0 ? 1 : max_rank)]),  // uninitialized on purpose
      DW_(static_cast<Eigen::Index>(max_rank), static_cast<Eigen::Index>(max_rank)) {}

WoodburyRowUpdate::WoodburyRowUpdate(FactoredBase& base, std::size_t max_rank)
    : base_(base), n_(base.size()), max_rank_(max_rank),
      W_(new double[n_ * (max_rank == 0 ? 1 : max_rank)]),  // uninitialized on purpose
      DW_(static_cast<Eigen::Index>(max_rank), static_cast<Eigen::Index>(max_rank)) {}

bool WoodburyRowUpdate::set_row(int i, SparseRow delta) {
  if (delta.cols.empty() && slot_.count(i) == 0) return true;  // row equal to A0's: nothing to add
  if (auto it = slot_.find(i); it != slot_.end()) {
    delta_[it->second] = std::move(delta);
    row_dirty_[it->second] = 1;
    return true;
  }
  if (rows_.size() >= max_rank_) return false;
  slot_[i] = rows_.size();
  rows_.push_back(i);
  delta_.push_back(std::move(delta));
  row_dirty_.push_back(1);
  return true;
}

Outcome<bool> WoodburyRowUpdate::refresh_capacitance() {
  const std::size_t r = rows_.size(), ld = max_rank_, k0 = solved_;
  double* W = W_.get();
  // New slots are appended, so the columns to solve are k0..r-1: block solves of at most kBlock
  // columns (one pass over the factors each; the work array is n x kBlock).
  constexpr std::size_t kBlock = 64;
  for (std::size_t b = k0; b < r; b += kBlock) {
    const std::size_t m = std::min(kBlock, r - b);
    for (std::size_t j = 0; j < n_; ++j) std::fill_n(W + j * ld + b, m, 0.0);
    for (std::size_t k = b; k < b + m; ++k) W[static_cast<std::size_t>(rows_[k]) * ld + k] = 1.0;
    if (!base_.apply_inverse_block(W + b, ld, m))
      return Error{"", base_.name() + " solve with the base factorization failed", ErrorKind::numerical};
    stats_.columns += static_cast<long long>(m);
  }
  solved_ = r;
  for (std::size_t l = 0; l < r; ++l) {
    const SparseRow& d = delta_[l];
    auto row = DW_.row(static_cast<Eigen::Index>(l));
    // A changed D row needs all of DW's row l (contiguous rows of W); any other only the new columns.
    const std::size_t from = row_dirty_[l] != 0 ? 0 : k0;
    for (std::size_t k = from; k < r; ++k) row[static_cast<Eigen::Index>(k)] = 0.0;
    for (std::size_t t = 0; t < d.cols.size(); ++t) {
      const double a = d.vals[t];
      const double* Wj = W + static_cast<std::size_t>(d.cols[t]) * ld;
      for (std::size_t k = from; k < r; ++k) row[static_cast<Eigen::Index>(k)] += a * Wj[k];
    }
  }
  std::fill(row_dirty_.begin(), row_dirty_.end(), 0);
  return true;
}

Outcome<std::vector<double>> WoodburyRowUpdate::apply(const Eigen::PartialPivLU<Eigen::MatrixXd>& cap, const std::vector<double>& b) const {
  std::vector<double> y(n_);
  if (!base_.apply_inverse(b.data(), y.data())) return Error{"", base_.name() + " solve with the base factorization failed", ErrorKind::numerical};
  const std::size_t r = rows_.size(), ld = max_rank_;
  if (r == 0) return y;
  Eigen::VectorXd z(static_cast<Eigen::Index>(r));
  for (std::size_t k = 0; k < r; ++k) z[static_cast<Eigen::Index>(k)] = dot(delta_[k], y.data());
  const Eigen::VectorXd c = cap.solve(z);
  const double* W = W_.get();
  for (std::size_t j = 0; j < n_; ++j) {
    const double* Wj = W + j * ld;
    double s = 0.0;
    for (std::size_t k = 0; k < r; ++k) s += Wj[k] * c[static_cast<Eigen::Index>(k)];
    y[j] -= s;
  }
  return y;
}

std::vector<double> WoodburyRowUpdate::multiply(const std::vector<double>& x) const {
  std::vector<double> y(n_);
  base_.multiply(x.data(), y.data());
  for (std::size_t k = 0; k < rows_.size(); ++k) y[static_cast<std::size_t>(rows_[k])] += dot(delta_[k], x.data());
  return y;
}

Outcome<std::vector<double>> WoodburyRowUpdate::solve(const std::vector<double>& b, double tol, int max_refinements) {
  const auto t0 = Clock::now();
  if (b.size() != n_) return Error{"", "Woodbury solve: right-hand side size differs from the matrix", ErrorKind::internal};
  if (auto ok = refresh_capacitance(); !ok) return ok.errors();
  const auto r = static_cast<Eigen::Index>(rows_.size());
  Eigen::MatrixXd C = Eigen::MatrixXd::Identity(r, r) + DW_.topLeftCorner(r, r);
  Eigen::PartialPivLU<Eigen::MatrixXd> cap(r > 0 ? C : Eigen::MatrixXd::Identity(1, 1));
  // rcond is relative to ||C||; C = I + D W is singular when A is, and a small C (a 1 x 1 C of
  // 1e-16) has rcond 1: also bound 1 / ||C^-1|| = rcond ||C|| against the identity's scale.
  stats_.capacitance_rcond = r > 0 ? std::min(cap.rcond(), cap.rcond() * C.cwiseAbs().colwise().sum().maxCoeff()) : 1.0;
  if (!(stats_.capacitance_rcond > 1e-14))
    return Error{"", "Woodbury capacitance matrix singular to working precision (rcond " + format_number(stats_.capacitance_rcond) + ")",
                 ErrorKind::numerical};
  auto x = apply(cap, b);
  if (!x) return x.errors();
  const double nb = norm2(b);
  stats_.refinements = 0;
  for (;;) {
    std::vector<double> res = multiply(*x);
    for (std::size_t j = 0; j < n_; ++j) res[j] = b[j] - res[j];
    stats_.residual = nb > 0.0 ? norm2(res) / nb : norm2(res);
    if (stats_.residual <= tol) break;
    if (stats_.refinements >= max_refinements)
      return Error{"", "Woodbury update residual " + format_number(stats_.residual) + " above " + format_number(tol) + " after " +
                           std::to_string(stats_.refinements) + " corrections",
                   ErrorKind::numerical};
    auto dx = apply(cap, res);
    if (!dx) return dx.errors();
    for (std::size_t j = 0; j < n_; ++j) (*x)[j] += (*dx)[j];
    ++stats_.refinements;
  }
  stats_.solve_s = seconds_since(t0);
  return x;
}

}  // namespace ccmpd
