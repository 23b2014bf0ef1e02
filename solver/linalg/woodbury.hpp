#pragma once
// Solves with a sparse matrix that differs from an already factorized one in a few rows, without
// refactorizing: bond breaking and FEM -> PD switching change only the rows of the nodes near the
// change: breaking a bond is a low-rank change of K.
#include <Eigen/Dense>

#include <cstddef>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "core/error.hpp"
#include "linalg/sparse_solver.hpp"

namespace ccmpd {

/// One sparse row: ascending column indices and their values.
struct SparseRow {
  std::vector<int> cols;
  std::vector<double> vals;
};

struct WoodburyStats {
  double residual = 0.0;       // ||A x - b|| / ||b|| of the last solve (A = A0 + E_R D, exact rows)
  double capacitance_rcond = 1.0;  // min(rcond, 1/||C^-1||_1) of C = I + D W (Eigen's estimate)
  int refinements = 0;         // correction solves of the last solve
  long long columns = 0;       // A0 solves spent on columns of W since construction
  double solve_s = 0.0;        // wall seconds of the last solve (W columns included)
};

/// The base A0 of a row update: its inverse from kept factors, and its product. The UMFPACK LU of
/// the direct driver (SparseLUBase) or a distributed factorization (MUMPS through PETSc, in
/// fracture/petsc_backend.cpp) on vectors every rank holds whole; there each call is collective.
class FactoredBase {
 public:
  virtual ~FactoredBase() = default;
  virtual std::size_t size() const = 0;
  /// z = A0^-1 v with the factors alone (no refinement); false on failure.
  virtual bool apply_inverse(const double* v, double* z) = 0;
  /// X = A0^-1 X for m right-hand sides: X has size() rows of leading dimension ld (row-major).
  virtual bool apply_inverse_block(double* X, std::size_t ld, std::size_t m) = 0;
  /// y = A0 x.
  virtual void multiply(const double* x, double* y) const = 0;
  /// What factorized A0, for messages ("UMFPACK").
  virtual std::string name() const = 0;
};

/// The UMFPACK LU of A0 (both kept by reference).
class SparseLUBase final : public FactoredBase {
 public:
  SparseLUBase(SparseLU& lu, const CsrMatrix& A0) : lu_(lu), A0_(A0) {}
  std::size_t size() const override { return static_cast<std::size_t>(A0_.rows()); }
  bool apply_inverse(const double* v, double* z) override { return lu_.apply_inverse(v, z); }
  bool apply_inverse_block(double* X, std::size_t ld, std::size_t m) override { return static_cast<bool>(lu_.apply_inverse_block(X, ld, m)); }
  void multiply(const double* x, double* y) const override;
  std::string name() const override { return "UMFPACK"; }

 private:
  SparseLU& lu_;
  const CsrMatrix& A0_;
};

/// A = A0 + E_R D with A0 factorized (FactoredBase) and D the differences of the rows R (|R| = rank):
/// Woodbury's identity in row form (Hager 1989, "Updating the inverse of a matrix", SIAM Rev. 31),
///   A^-1 b = y - W (I + D W)^-1 D y,   y = A0^-1 b,   W = A0^-1 E_R  (n x |R|).
/// A row entering R costs one A0 solve (its column of W); a row already in R only changes D.
/// Each solve factorizes the |R| x |R| capacitance matrix I + D W (dense LU). W is stored row-major
/// (n x max_rank doubles), so that D W and W c read contiguous rows.
class WoodburyRowUpdate {
 public:
  /// `lu` must hold the factorization of `A0`; both must outlive this object.
  WoodburyRowUpdate(SparseLU& lu, const CsrMatrix& A0, std::size_t max_rank);
  /// Any factorized base (it must outlive this object).
  WoodburyRowUpdate(FactoredBase& base, std::size_t max_rank);

  /// Row i of A becomes (A0 row i) + delta (replacing an earlier delta of row i; an empty delta
  /// makes row i equal to A0's again). Returns false, and changes nothing, when row i is new and
  /// the rank is already max_rank: the caller refactorizes.
  bool set_row(int i, SparseRow delta);

  std::size_t rank() const { return rows_.size(); }
  bool has_row(int i) const { return slot_.count(i) != 0; }
  std::size_t max_rank() const { return max_rank_; }

  /// x with A x = b; residual checked against the exact rows and corrected (at most
  /// max_refinements more solves) while above tol. An error (ErrorKind::numerical) when the
  /// capacitance matrix is singular to working precision or the residual stays above tol.
  Outcome<std::vector<double>> solve(const std::vector<double>& b, double tol, int max_refinements = 2);

  /// A x (A0 x plus the rows in R).
  std::vector<double> multiply(const std::vector<double>& x) const;

  const WoodburyStats& stats() const { return stats_; }

 private:
  std::unique_ptr<FactoredBase> own_;        // the SparseLU constructor's adaptor
  FactoredBase& base_;
  std::size_t n_, max_rank_;
  std::vector<int> rows_;                    // slot -> row index
  std::unordered_map<int, std::size_t> slot_;  // row index -> slot
  std::vector<SparseRow> delta_;             // slot -> D row
  std::unique_ptr<double[]> W_;              // n x max_rank, row-major; columns 0..rank-1 used
  Eigen::MatrixXd DW_;                       // max_rank x max_rank; rank x rank used
  std::vector<std::uint8_t> row_dirty_;      // DW rows to recompute (their D row changed)
  std::size_t solved_ = 0;                   // columns 0..solved_-1 of W are solved
  WoodburyStats stats_;

  Outcome<bool> refresh_capacitance();
  Outcome<std::vector<double>> apply(const Eigen::PartialPivLU<Eigen::MatrixXd>& cap, const std::vector<double>& b) const;
};

}  // namespace ccmpd
