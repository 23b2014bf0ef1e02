#include "linalg/sparse_solver.hpp"

#include <dlfcn.h>
#include <umfpack.h>

#include <chrono>
#include <cmath>

#include "core/elapsed.hpp"

namespace ccmpd {

namespace {

std::string umfpack_status(long status) {
  switch (status) {
    case UMFPACK_WARNING_singular_matrix: return "matrix is singular";
    case UMFPACK_ERROR_out_of_memory: return "out of memory";
    case UMFPACK_ERROR_invalid_matrix: return "invalid matrix";
    case UMFPACK_ERROR_different_pattern: return "pattern changed";
    default: return "UMFPACK status " + std::to_string(status);
  }
}
}  // namespace

SparseLU::SparseLU(SolverOptions options) : options_(options) {}

SparseLU::~SparseLU() {
  if (numeric_ != nullptr) umfpack_dl_free_numeric(&numeric_);
  if (symbolic_ != nullptr) umfpack_dl_free_symbolic(&symbolic_);
}

Outcome<bool> SparseLU::factorize(const CsrMatrix& K) {
  if (K.rows() != K.cols()) return Error{"", "the matrix is not square", ErrorKind::internal};
  if (!K.isCompressed()) return Error{"", "the matrix is not compressed", ErrorKind::internal};
  const auto n = static_cast<long>(K.rows());
  const auto nnz = static_cast<std::size_t>(K.nonZeros());
  // The CSR arrays of K are the CSC arrays of K^T: UMFPACK factorizes K^T and solves with
  // UMFPACK_At, which gives K x = b without a transpose copy.
  bool same = symbolic_ != nullptr && Ap_.size() == static_cast<std::size_t>(n + 1) && Ai_.size() == nnz;
  const int* op = K.outerIndexPtr();
  const int* ip = K.innerIndexPtr();
  if (same) {
    for (long k = 0; k <= n && same; ++k) same = Ap_[static_cast<std::size_t>(k)] == op[k];
    for (std::size_t k = 0; k < nnz && same; ++k) same = Ai_[k] == ip[k];
  }
  double control[UMFPACK_CONTROL], info[UMFPACK_INFO];
  umfpack_dl_defaults(control);
  control[UMFPACK_IRSTEP] = 0;
  if (options_.metis_ordering) control[UMFPACK_ORDERING] = UMFPACK_ORDERING_METIS;
  if (numeric_ != nullptr) umfpack_dl_free_numeric(&numeric_);
  Lp_.clear(); Up_.clear(); Li_.clear(); Ui_.clear(); Lx_.clear(); Ux_.clear();  // block-solve copies are stale
  stats_.reused_symbolic = same;
  stats_.analyse_s = 0.0;
  if (!same) {
    if (symbolic_ != nullptr) umfpack_dl_free_symbolic(&symbolic_);
    Ap_.assign(op, op + n + 1);
    Ai_.assign(ip, ip + nnz);
    const auto t0 = Clock::now();
    const long st = umfpack_dl_symbolic(n, n, Ap_.data(), Ai_.data(), K.valuePtr(), &symbolic_, control, info);
    stats_.analyse_s = seconds_since(t0);
    if (st != UMFPACK_OK) {
      symbolic_ = nullptr;
      return Error{"", "symbolic analysis failed: " + umfpack_status(st), ErrorKind::numerical};
    }
  }
  Ax_.assign(K.valuePtr(), K.valuePtr() + nnz);
  const auto t1 = Clock::now();
  const long st = umfpack_dl_numeric(Ap_.data(), Ai_.data(), Ax_.data(), symbolic_, &numeric_, control, info);
  stats_.factor_s = seconds_since(t1);
  stats_.rcond = info[UMFPACK_RCOND];
  if (st != UMFPACK_OK) {
    if (numeric_ != nullptr) umfpack_dl_free_numeric(&numeric_);
    numeric_ = nullptr;
    return Error{"", "numeric factorization failed: " + umfpack_status(st) + " (rcond " + format_number(stats_.rcond) + ")",
                 ErrorKind::numerical};
  }
  K_ = &K;
  return true;
}

namespace {
// r = b - K x with long double accumulation: the refinement must see residuals below the rounding
// of a double product |K| |x| eps, which at 129k dofs is ~1e-13 of ||b|| and would leave the sum of
// the free-node residuals (= the out-of-balance of a pure-FEM model) near 1e-12.
void residual_ld(const CsrMatrix& K, const double* x, const double* b, double* r) {
  const auto n = K.rows();
  const int* op = K.outerIndexPtr();
  const int* ip = K.innerIndexPtr();
  const double* v = K.valuePtr();
#pragma omp parallel for schedule(static)
  for (Eigen::Index i = 0; i < n; ++i) {
    long double acc = b[i];
    for (int k = op[i]; k < op[i + 1]; ++k) acc -= static_cast<long double>(v[k]) * x[ip[k]];
    r[i] = static_cast<double>(acc);
  }
}
}  // namespace

double relative_residual(const CsrMatrix& K, const std::vector<double>& x, const std::vector<double>& b) {
  std::vector<double> r(b.size());
  residual_ld(K, x.data(), b.data(), r.data());
  double nr = 0, nb = 0;
  for (std::size_t k = 0; k < b.size(); ++k) {
    nr += r[k] * r[k];
    nb += b[k] * b[k];
  }
  return nb > 0.0 ? std::sqrt(nr / nb) : std::sqrt(nr);
}

Outcome<std::vector<double>> SparseLU::solve(const std::vector<double>& b) {
  if (numeric_ == nullptr || K_ == nullptr) return Error{"", "solve before factorize", ErrorKind::internal};
  if (b.size() != static_cast<std::size_t>(K_->rows())) return Error{"", "right-hand side has the wrong size", ErrorKind::internal};
  double control[UMFPACK_CONTROL], info[UMFPACK_INFO];
  umfpack_dl_defaults(control);
  control[UMFPACK_IRSTEP] = 0;
  const auto t0 = Clock::now();
  std::vector<double> x(b.size(), 0.0);
  auto one = [&](const double* rhs, double* out) {
    return umfpack_dl_solve(UMFPACK_At, Ap_.data(), Ai_.data(), Ax_.data(), out, rhs, numeric_, control, info);
  };
  long st = one(b.data(), x.data());
  if (st != UMFPACK_OK) return Error{"", "solve failed: " + umfpack_status(st), ErrorKind::numerical};
  stats_.refinements = 0;
  stats_.residual = relative_residual(*K_, x, b);
  std::vector<double> r(b.size()), d(b.size());
  while (stats_.residual > options_.residual_tol && stats_.refinements < options_.max_refinements) {
    residual_ld(*K_, x.data(), b.data(), r.data());
    st = one(r.data(), d.data());
    if (st != UMFPACK_OK) return Error{"", "refinement solve failed: " + umfpack_status(st), ErrorKind::numerical};
    for (std::size_t k = 0; k < x.size(); ++k) x[k] += d[k];
    ++stats_.refinements;
    stats_.residual = relative_residual(*K_, x, b);
  }
  stats_.solve_s = seconds_since(t0);
  if (!std::isfinite(stats_.residual))
    return Error{"", "solve produced non-finite values", ErrorKind::numerical};
  return x;
}

Outcome<bool> SparseLU::extract_factors() {
  long lnz = 0, unz = 0, nrow = 0, ncol = 0, nz_udiag = 0;
  if (umfpack_dl_get_lunz(&lnz, &unz, &nrow, &ncol, &nz_udiag, numeric_) != UMFPACK_OK || nrow != ncol)
    return Error{"", "UMFPACK get_lunz failed", ErrorKind::internal};
  const auto n = static_cast<std::size_t>(nrow);
  std::vector<long> Lj(static_cast<std::size_t>(lnz)), Ui(static_cast<std::size_t>(unz));
  Lp_.resize(n + 1);
  Up_.resize(n + 1);
  Lx_.resize(static_cast<std::size_t>(lnz));
  Ux_.resize(static_cast<std::size_t>(unz));
  P_.resize(n);
  Q_.resize(n);
  row_scale_.resize(n);
  long do_recip = 0;
  const long st = umfpack_dl_get_numeric(Lp_.data(), Lj.data(), Lx_.data(), Up_.data(), Ui.data(), Ux_.data(), P_.data(), Q_.data(),
                                         nullptr, &do_recip, row_scale_.data(), numeric_);
  if (st != UMFPACK_OK) return Error{"", "UMFPACK get_numeric failed: " + umfpack_status(st), ErrorKind::numerical};
  if (do_recip == 0)
    for (double& s : row_scale_) s = 1.0 / s;
  for (std::size_t k = 0; k < n; ++k)  // the block solves take the diagonal as the last entry
    if (Up_[k + 1] <= Up_[k] || Ui[static_cast<std::size_t>(Up_[k + 1] - 1)] != static_cast<long>(k) || Lp_[k + 1] <= Lp_[k] ||
        Lj[static_cast<std::size_t>(Lp_[k + 1] - 1)] != static_cast<long>(k)) {
      Lp_.clear();
      return Error{"", "the LU factors have a zero pivot (singular matrix)", ErrorKind::numerical};
    }
  Li_.assign(Lj.begin(), Lj.end());  // n < 2^31: 32-bit indices halve the index memory
  Ui_.assign(Ui.begin(), Ui.end());
  return true;
}

Outcome<bool> SparseLU::apply_inverse_block(double* X, std::size_t ld, std::size_t m) {
  if (numeric_ == nullptr) return Error{"", "apply_inverse_block before factorize", ErrorKind::internal};
  if (m == 0) return true;
  if (Lp_.empty())
    if (auto e = extract_factors(); !e) return e.errors();
  const std::size_t n = P_.size();
  std::vector<double> T(n * m);
  // T = Q^T X (row k of T = row Q[k] of X).
  for (std::size_t k = 0; k < n; ++k) std::copy_n(X + static_cast<std::size_t>(Q_[k]) * ld, m, T.data() + k * m);
  // U^T z = T, forward: U by columns is U^T by rows, its diagonal last.
  for (std::size_t k = 0; k < n; ++k) {
    double* Tk = T.data() + k * m;
    const long b = Up_[k], e = Up_[k + 1];
    for (long t = b; t + 1 < e; ++t) {
      const double u = Ux_[static_cast<std::size_t>(t)];
      const double* Ti = T.data() + static_cast<std::size_t>(Ui_[static_cast<std::size_t>(t)]) * m;
      for (std::size_t c = 0; c < m; ++c) Tk[c] -= u * Ti[c];
    }
    const double d = 1.0 / Ux_[static_cast<std::size_t>(e - 1)];
    for (std::size_t c = 0; c < m; ++c) Tk[c] *= d;
  }
  // L^T w = z, backward: L by rows is L^T by columns, unit diagonal last.
  for (std::size_t j = n; j-- > 0;) {
    const double* Tj = T.data() + j * m;
    const long b = Lp_[j], e = Lp_[j + 1];
    for (long t = b; t + 1 < e; ++t) {
      const double l = Lx_[static_cast<std::size_t>(t)];
      double* Tk = T.data() + static_cast<std::size_t>(Li_[static_cast<std::size_t>(t)]) * m;
      for (std::size_t c = 0; c < m; ++c) Tk[c] -= l * Tj[c];
    }
  }
  // X = R P^T w (row P[k] of X = s[P[k]] row k of T).
  for (std::size_t k = 0; k < n; ++k) {
    const auto i = static_cast<std::size_t>(P_[k]);
    const double s = row_scale_[i];
    double* Xi = X + i * ld;
    const double* Tk = T.data() + k * m;
    for (std::size_t c = 0; c < m; ++c) Xi[c] = s * Tk[c];
  }
  return true;
}

bool SparseLU::apply_inverse(const double* v, double* z) const {
  double control[UMFPACK_CONTROL], info[UMFPACK_INFO];
  umfpack_dl_defaults(control);
  control[UMFPACK_IRSTEP] = 0;
  return umfpack_dl_solve(UMFPACK_At, Ap_.data(), Ai_.data(), Ax_.data(), z, v, numeric_, control, info) == UMFPACK_OK;
}

Outcome<std::vector<double>> SparseLU::solve_nearby(const CsrMatrix& K, const std::vector<double>& b, double tol, int max_iter,
                                                    int& iterations) {
  iterations = 0;
  if (numeric_ == nullptr) return Error{"", "solve_nearby before factorize", ErrorKind::internal};
  const auto n = static_cast<Eigen::Index>(b.size());
  if (K.rows() != n || static_cast<std::size_t>(Ap_.size()) != b.size() + 1)
    return Error{"", "solve_nearby: size differs from the factorized matrix", ErrorKind::internal};
  const auto t0 = Clock::now();
  using Vec = Eigen::VectorXd;
  Eigen::Map<const Vec> B(b.data(), n);
  const double nb = B.norm();
  std::vector<double> x(b.size(), 0.0);
  if (nb == 0.0) return x;
  // Right preconditioning: K M^-1 y = b, x = M^-1 y; Arnoldi on K M^-1 with Givens rotations.
  const int m = max_iter;
  std::vector<Vec> V;
  V.reserve(static_cast<std::size_t>(m + 1));
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(m + 1, m);
  Vec cs = Vec::Zero(m), sn = Vec::Zero(m), g = Vec::Zero(m + 1);
  V.push_back(B / nb);
  g[0] = nb;
  Vec z(n), w(n);
  int k = 0;
  bool converged = false;
  for (; k < m; ++k) {
    if (!apply_inverse(V[static_cast<std::size_t>(k)].data(), z.data())) return Error{"", "preconditioner solve failed", ErrorKind::numerical};
    w = K * z;
    for (int i = 0; i <= k; ++i) {  // modified Gram-Schmidt
      H(i, k) = w.dot(V[static_cast<std::size_t>(i)]);
      w -= H(i, k) * V[static_cast<std::size_t>(i)];
    }
    const double hk1 = w.norm();
    H(k + 1, k) = hk1;
    for (int i = 0; i < k; ++i) {
      const double t = cs[i] * H(i, k) + sn[i] * H(i + 1, k);
      H(i + 1, k) = -sn[i] * H(i, k) + cs[i] * H(i + 1, k);
      H(i, k) = t;
    }
    const double r = std::hypot(H(k, k), H(k + 1, k));
    cs[k] = H(k, k) / r;
    sn[k] = H(k + 1, k) / r;
    H(k, k) = r;
    H(k + 1, k) = 0.0;
    g[k + 1] = -sn[k] * g[k];
    g[k] = cs[k] * g[k];
    if (std::fabs(g[k + 1]) / nb <= 0.1 * tol || hk1 == 0.0) { ++k; converged = true; break; }
    V.push_back(w / hk1);
  }
  iterations = k;
  // y = H^-1 g (upper triangular k x k), x = M^-1 (V y).
  Vec y = H.topLeftCorner(k, k).triangularView<Eigen::Upper>().solve(g.head(k));
  Vec vy = Vec::Zero(n);
  for (int i = 0; i < k; ++i) vy += y[i] * V[static_cast<std::size_t>(i)];
  if (!apply_inverse(vy.data(), x.data())) return Error{"", "preconditioner solve failed", ErrorKind::numerical};
  stats_.residual = relative_residual(K, x, b);
  stats_.solve_s = seconds_since(t0);
  stats_.refinements = 0;
  if (!converged && stats_.residual > tol)
    return Error{"", "GMRES did not converge in " + std::to_string(m) + " iterations", ErrorKind::numerical};
  if (stats_.residual > tol) return Error{"", "GMRES residual " + format_number(stats_.residual) + " above tolerance", ErrorKind::numerical};
  return x;
}

std::string blas_in_use() {
  void* sym = dlsym(RTLD_DEFAULT, "dgemm_");
  if (sym == nullptr) return "no dgemm_ in this process";
  Dl_info dl{};
  std::string out = dladdr(sym, &dl) != 0 && dl.dli_fname != nullptr ? dl.dli_fname : "unknown library";
  using ConfigFn = char* (*)();
  if (auto* cfg = reinterpret_cast<ConfigFn>(dlsym(RTLD_DEFAULT, "openblas_get_config")); cfg != nullptr)
    out += std::string(" (") + cfg() + ")";
  return out;
}

}  // namespace ccmpd
