#pragma once
// Products with a 3x3 block CSR matrix whose rows repeat. On a uniform grid the Hex8 rows of one
// material are the same numbers at the same offsets (block column - block row) in every interior
// node: such rows are kept once, as a "kind", and read from there. A product then reads one kind
// number per row instead of 27 blocks of values and column indices (on the full Brokenshire model
// the matrix's bytes were what its products waited for, docs/benchmarks.md). Rows that match no
// other row, and rows forgotten after a change of their values, are read from the CSR itself.
//
// The CSR is PETSc's SeqBAIJ layout: block row i holds blocks ia[i] .. ia[i+1] with block
// columns ja (ascending) and 9 values per block, column-major (a[9k + 3c + r] is row r, column c).
#include <cstddef>
#include <vector>

namespace ccmpd {

class RepeatedBlockRows {
 public:
  /// Finds the rows [0, m) of the CSR that share their offsets and values (exactly) with another
  /// row; `first_column` is the block column of local row 0 (the offsets are taken from the
  /// diagonal block's column, first_column + i). Rows with columns outside [0, columns) are kept
  /// out of the kinds.
  void build(int m, int first_column, int columns, const int* ia, const int* ja, const double* a);
  /// Row i's values may change: it is read from the CSR from now on.
  void forget(int i);
  /// Row i was written over: it keeps its kind if the CSR row still holds the kind's numbers
  /// (a break rewrites the rows around it, most with the same values), else it is forgotten.
  void recheck(int i, const int* ia, const int* ja, const double* a);
  /// y[0 .. 3m) = A x, x indexed by the CSR's block columns (3 values each).
  void multiply(const int* ia, const int* ja, const double* a, const double* x, double* y) const;
  std::size_t rows() const { return kind_.size(); }
  /// Rows read from a kind.
  std::size_t shared_rows() const { return shared_; }
  std::size_t kinds() const { return start_.empty() ? 0 : start_.size() - 1; }

 private:
  int first_column_ = 0;
  std::vector<int> kind_;     // per row: its kind, or -1 (read from the CSR)
  std::vector<int> start_;    // kind k's blocks: [start_[k], start_[k + 1]) of offset_ and value_
  std::vector<int> offset_;   // the block's column less the row's diagonal column
  std::vector<double> value_; // 9 per block, as in the CSR
  std::size_t shared_ = 0;
};

}  // namespace ccmpd
