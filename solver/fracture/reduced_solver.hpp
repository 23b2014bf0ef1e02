#pragma once
// Backends for the reduced systems K_ff x = b of the crack driver: a sequence of nearby matrices
// (one per bond state and typing). A new backend (a distributed solver) implements ReducedSolver in
// one file and is chosen in make_reduced_solver.
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "fracture/params.hpp"
#include "core/progress.hpp"
#include "linalg/sparse_solver.hpp"

namespace ccmpd::fracture {

/// What the solves of a run cost and how well they went (summed over both typings' operators).
struct SolveCounters {
  double assemble_s = 0, reduce_s = 0, analyse_s = 0, factor_s = 0, solve_s = 0, rows_s = 0, woodbury_s = 0;
  int solves = 0, factorizations = 0, symbolic_reused = 0, gmres_solves = 0, gmres_iterations = 0;
  int woodbury_solves = 0, woodbury_max_rank = 0;
  long long woodbury_columns = 0, rows_recomputed = 0, iterations = 0;
  double worst_residual = 0, min_rcond = 1.0, min_capacitance_rcond = 1.0;
  int refinements = 0, max_refinements = 0;  // explicit refinement steps of the LU solves (total, most in one)
};

/// The last solve of one operator, for the history.
struct LastSolve {
  double residual = 0.0;
  int iterations = 0;
};

// Stability guards (docs/stability.md): a factorization whose condition estimate is below
// kMinRcond is singular to working precision (a rigid-body mode the supports leave free), and a
// solve whose residual stays above kMaxResidual after refinement is not trusted.
inline constexpr double kMinRcond = 1e-13;
inline constexpr double kMaxResidual = 1e-8;
// Residual target of a Woodbury or GMRES update (relative, ||K u - f|| / ||f||).
inline constexpr double kUpdateTol = 1e-12;

class ReducedSolver {
 public:
  virtual ~ReducedSolver() = default;
  /// Solves K_ff x = b for a newly assembled K_ff; x holds a warm start on entry (may be empty)
  /// and the solution on exit. `fraction` is the run's fraction done, for progress lines.
  virtual std::optional<std::vector<Error>> solve(const CsrMatrix& Kff, const std::vector<double>& b, std::vector<double>& x,
                                                  double fraction, SolveCounters& c, LastSolve& last) = 0;
  /// The LU factorization of the last matrix factorized, for row updates (nullptr: none).
  virtual SparseLU* factorization() { return nullptr; }
  /// What the result's solver block calls this backend.
  virtual std::string name() const = 0;
};

/// The backend that solver.type names.
std::unique_ptr<ReducedSolver> make_reduced_solver(const SolverParams& p, Progress& progress);

}  // namespace ccmpd::fracture
