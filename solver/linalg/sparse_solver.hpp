#pragma once
// Direct sparse LU for the (non-symmetric) coupled CCM-PD operator: UMFPACK, 64-bit interface
// (umfpack_dl_*; METIS or AMD ordering, OpenBLAS underneath: docs/benchmarks.md). The symbolic analysis is kept while the sparsity
// pattern is unchanged; UMFPACK's own refinement is off (IRSTEP = 0) and replaced by an explicit
// residual check ||K x - b|| / ||b|| with optional iterative refinement steps.
#include <Eigen/SparseCore>

#include <string>
#include <vector>

#include "core/error.hpp"

namespace ccmpd {

using CsrMatrix = Eigen::SparseMatrix<double, Eigen::RowMajor, int>;

struct SolveStats {
  double rcond = 0.0;            // UMFPACK Info[UMFPACK_RCOND] of the last factorization
  double residual = 0.0;         // ||K x - b|| / ||b|| after refinement
  int refinements = 0;           // explicit refinement steps taken
  bool reused_symbolic = false;  // the last factorization reused the symbolic analysis
  double analyse_s = 0.0, factor_s = 0.0, solve_s = 0.0;  // wall seconds of the last calls
};

struct SolverOptions {
  double residual_tol = 1e-10;   // refine while ||K x - b|| / ||b|| exceeds this
  int max_refinements = 3;
  bool metis_ordering = false;   // UMFPACK_ORDERING_METIS instead of the default (AMD/COLAMD)
};

/// LU factorization of a square CSR matrix with UMFPACK. Not copyable (owns UMFPACK objects).
class SparseLU {
 public:
  explicit SparseLU(SolverOptions options = {});
  ~SparseLU();
  SparseLU(const SparseLU&) = delete;
  SparseLU& operator=(const SparseLU&) = delete;

  /// Factorizes K (analysis reused when K has the pattern of the previous call). K is kept by
  /// reference for the residual check: it must outlive the solves.
  Outcome<bool> factorize(const CsrMatrix& K);

  /// x with K x = b, residual checked (and refined) against the factorized K.
  Outcome<std::vector<double>> solve(const std::vector<double>& b);

  /// x with K x = b for a matrix K near the factorized one (same size, any pattern): GMRES without
  /// restart, right-preconditioned by this factorization (K0^-1 K = I + a low-rank, small change
  /// when bonds break, so few iterations). Converged when ||K x - b|| / ||b|| <= tol; an error
  /// (ErrorKind::numerical) after max_iter iterations, so that the caller refactorizes.
  /// `iterations` gets the count either way.
  Outcome<std::vector<double>> solve_nearby(const CsrMatrix& K, const std::vector<double>& b, double tol, int max_iter,
                                            int& iterations);

  bool factorized() const { return numeric_ != nullptr; }

  /// z = K0^-1 v with the factors alone (no residual check, no refinement); false on failure.
  bool apply_inverse(const double* v, double* z) const;

  /// X = K0^-1 X for m right-hand sides at once: X has n rows of leading dimension ld (row-major),
  /// columns 0..m-1 used. The factors are copied out of UMFPACK (umfpack_dl_get_numeric, about 12
  /// bytes per factor entry) on first use after a factorization; then one pass over L and U serves
  /// all m columns: K^T = R^-1 P^T L U Q^T (UMFPACK's P R A Q = L U of A = K^T), so
  /// K^-1 = R P^T L^-T U^-T Q^T.
  Outcome<bool> apply_inverse_block(double* X, std::size_t ld, std::size_t m);
  /// Entries of L + U (0 before the first block solve after a factorization).
  std::size_t factor_entries() const { return Li_.size() + Ui_.size(); }
  const SolveStats& stats() const { return stats_; }

 private:
  SolverOptions options_;
  const CsrMatrix* K_ = nullptr;
  std::vector<long> Ap_, Ai_;  // the pattern (CSR of K = CSC of K^T), 64-bit
  std::vector<double> Ax_;     // the values that were factorized
  // Factors for block solves (apply_inverse_block), extracted lazily: L by rows, U by columns,
  // the diagonal last in each; permutations; row scale s (multiply row i of K^T by s[i]).
  std::vector<long> Lp_, Up_, P_, Q_;
  std::vector<int> Li_, Ui_;
  std::vector<double> Lx_, Ux_, row_scale_;
  Outcome<bool> extract_factors();
  void* symbolic_ = nullptr;
  void* numeric_ = nullptr;
  SolveStats stats_;
};

/// ||K x - b||_2 / ||b||_2 (0 when b = 0 and K x = 0).
double relative_residual(const CsrMatrix& K, const std::vector<double>& x, const std::vector<double>& b);

/// The shared library that provides dgemm_ in this process (dladdr), plus OpenBLAS's config
/// string when OpenBLAS is the one loaded: "which BLAS is in use", read at run time.
std::string blas_in_use();

}  // namespace ccmpd
