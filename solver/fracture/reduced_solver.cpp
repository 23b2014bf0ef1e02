#include "fracture/reduced_solver.hpp"

#include <Eigen/IterativeLinearSolvers>

#include <algorithm>

#include "core/elapsed.hpp"

namespace ccmpd::fracture {

namespace {

/// UMFPACK LU. After a change of K (fracture.update "gmres") it first tries GMRES right-
/// preconditioned by the last factorization and refactorizes when that does not converge.
class DirectSolver final : public ReducedSolver {
 public:
  explicit DirectSolver(const SolverParams& p) : P_(p), lu_(SolverOptions{p.lu_residual_tol, 3, p.metis}) {}

  std::optional<std::vector<Error>> solve(const CsrMatrix& Kff, const std::vector<double>& b, std::vector<double>& x, double,
                                          SolveCounters& c, LastSolve& last) override {
    ++c.solves;
    last.iterations = 0;
    if (P_.update == UpdateMode::gmres && P_.update_iterations > 0 && lu_.factorized()) {
      int it = 0;
      auto y = lu_.solve_nearby(Kff, b, kUpdateTol, P_.update_iterations, it);
      c.gmres_iterations += it;
      c.solve_s += lu_.stats().solve_s;
      if (y) {
        ++c.gmres_solves;
        last.residual = lu_.stats().residual;
        c.worst_residual = std::max(c.worst_residual, last.residual);
        x = std::move(*y);
        return std::nullopt;
      }
    }
    auto f = lu_.factorize(Kff);
    if (!f) {
      auto errors = f.errors();
      for (auto& e : errors)
        if (e.pointer.empty()) {
          e.pointer = "/supports";
          e.reason += ": the supports leave a rigid-body motion free";
        }
      return errors;
    }
    const auto& st = lu_.stats();
    if (!(st.rcond >= kMinRcond))
      return std::vector<Error>{{"/supports", "the stiffness is singular to working precision (UMFPACK rcond " + format_number(st.rcond) +
                                                  " < " + format_number(kMinRcond) + "): the supports leave a rigid-body motion free",
                                 ErrorKind::numerical}};
    c.analyse_s += st.analyse_s;
    c.factor_s += st.factor_s;
    ++c.factorizations;
    c.symbolic_reused += st.reused_symbolic ? 1 : 0;
    c.min_rcond = std::min(c.min_rcond, st.rcond);
    auto y = lu_.solve(b);
    if (!y) return y.errors();
    c.refinements += lu_.stats().refinements;
    c.max_refinements = std::max(c.max_refinements, lu_.stats().refinements);
    if (!(lu_.stats().residual <= kMaxResidual))
      return std::vector<Error>{{"", "the solve did not reach ||K u - f|| / ||f|| <= " + format_number(kMaxResidual) + " (residual " +
                                         format_number(lu_.stats().residual) + " after " + std::to_string(lu_.stats().refinements) +
                                         " refinement steps, rcond " + format_number(lu_.stats().rcond) + ")",
                                 ErrorKind::numerical}};
    c.solve_s += lu_.stats().solve_s;
    last.residual = lu_.stats().residual;
    c.worst_residual = std::max(c.worst_residual, last.residual);
    x = std::move(*y);
    return std::nullopt;
  }

  SparseLU* factorization() override { return lu_.factorized() ? &lu_ : nullptr; }

  std::string name() const override {
    return std::string("UMFPACK (umfpack_dl") + (P_.metis ? ", METIS ordering" : "") + "), IRSTEP 0, explicit residual check; changes of K: " +
           (P_.update == UpdateMode::woodbury ? "Woodbury row update of the last LU"
            : P_.update == UpdateMode::gmres  ? "GMRES preconditioned by the last LU"
                                              : "refactorization");
  }

 private:
  const SolverParams P_;
  SparseLU lu_;
};

/// BiCGSTAB with a Jacobi or ILUT preconditioner, warm-started from the previous solution.
class IterativeSolver final : public ReducedSolver {
 public:
  IterativeSolver(const SolverParams& p, Progress& progress) : P_(p), progress_(progress) {}

  std::optional<std::vector<Error>> solve(const CsrMatrix& Kff, const std::vector<double>& b, std::vector<double>& x, double fraction,
                                          SolveCounters& c, LastSolve& last) override {
    ++c.solves;
    const auto t = Clock::now();
    Eigen::Map<const Eigen::VectorXd> B(b.data(), static_cast<Eigen::Index>(b.size()));
    Eigen::VectorXd X0 = x.size() == b.size() ? Eigen::Map<const Eigen::VectorXd>(x.data(), static_cast<Eigen::Index>(x.size())).eval()
                                              : Eigen::VectorXd::Zero(static_cast<Eigen::Index>(b.size()));
    Eigen::VectorXd X;
    int it = 0;
    bool ok = false;
    if (P_.preconditioner == Preconditioner::jacobi) {
      Eigen::BiCGSTAB<CsrMatrix, Eigen::DiagonalPreconditioner<double>> s;
      s.compute(Kff);
      ok = iterate(s, B, X0, X, it, fraction);
    } else {
      Eigen::BiCGSTAB<CsrMatrix, Eigen::IncompleteLUT<double>> s;
      s.preconditioner().setDroptol(1e-4);
      s.preconditioner().setFillfactor(10);
      s.compute(Kff);
      ok = iterate(s, B, X0, X, it, fraction);
    }
    x.assign(X.data(), X.data() + X.size());
    last.residual = relative_residual(Kff, x, b);
    last.iterations = it;
    c.iterations += it;
    c.solve_s += seconds_since(t);
    if (!ok && !(last.residual <= 10.0 * P_.tolerance))
      return std::vector<Error>{{"/solver", "BiCGSTAB did not converge: relative residual " + format_number(last.residual) + " after " +
                                                std::to_string(it) + " iterations",
                                 ErrorKind::numerical}};
    c.worst_residual = std::max(c.worst_residual, last.residual);
    return std::nullopt;
  }

  std::string name() const override {
    return std::string("BiCGSTAB + ") + (P_.preconditioner == Preconditioner::jacobi ? "Jacobi" : "ILUT") + ", warm-started";
  }

 private:
  const SolverParams P_;
  Progress& progress_;

  // BiCGSTAB in rounds of kRound iterations, each restarted from the last iterate, so that a long
  // cold solve of the full model reports its residual and can be cancelled. A restart discards the
  // Krylov recurrence (rounds of 500 tripled the iterations of the coarse 3D model's cold solve,
  // 882 unrestarted), so the rounds are long: solves below kRound iterations are not restarted.
  static constexpr int kRound = 5000;
  template <class Solver>
  bool iterate(Solver& s, const Eigen::VectorXd& B, const Eigen::VectorXd& X0, Eigen::VectorXd& X, int& it, double fraction) {
    X = X0;
    it = 0;
    s.setTolerance(P_.tolerance);
    while (it < P_.max_iterations) {
      s.setMaxIterations(std::min(kRound, P_.max_iterations - it));
      X = s.solveWithGuess(B, X);
      it += static_cast<int>(s.iterations());
      if (s.info() == Eigen::Success) return true;
      if (s.iterations() == 0 || progress_.cancel_requested()) return false;
      progress_.report(fraction, "BiCGSTAB: " + std::to_string(it) + " iterations, relative residual " + format_number(s.error()));
    }
    return false;
  }
};

}  // namespace

std::unique_ptr<ReducedSolver> make_reduced_solver(const SolverParams& p, Progress& progress) {
  if (p.type == SolverType::iterative) return std::make_unique<IterativeSolver>(p, progress);
  return std::make_unique<DirectSolver>(p);
}

}  // namespace ccmpd::fracture
