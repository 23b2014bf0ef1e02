// solver.type "petsc": the whole system K u = f as a PETSc AIJ matrix (block size = dim, exact
// preallocation from the owned rows), solved by a KSP that is kept across the driver's re-solves.
// Default: GMRES(100), right-preconditioned (so that its residual is the true one), with GAMG
// smoothed aggregation and the rigid-body near-null space of the node coordinates; solver.
// petsc_options overrides any of it. After a change of K the preconditioner of the last cold solve
// is reused (warm start from the last u) and rebuilt only when a solve needs more than
// rebuild_factor times the cold iterations, fails, or misses the tolerance. When the options make the
// KSP a factorization (-ksp_type preonly -pc_type lu, e.g. MUMPS) and fracture.update is "woodbury"
// (its default there), the factors are kept and a changed K is solved by the Woodbury row update of
// linalg/woodbury.hpp on top of them, refactorized only when the changed rows pass
// fracture.update_rank (or what fits in kWoodburyBytes) or the update misses the tolerance.
#include <petscksp.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <sstream>
#include <stdexcept>

#include "core/elapsed.hpp"
#include "fracture/system_solver.hpp"
#include "linalg/repeated_block_rows.hpp"
#include "linalg/woodbury.hpp"

namespace ccmpd::fracture {

namespace {

/// A PETSc call that failed: its code and the first message PETSc gave for it.
struct PetscFailure : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// Keeps the first message of a PETSc error (PETSc then unwinds with the same code).
struct ErrorLog {
  std::string first;
};

PetscErrorCode keep_message(MPI_Comm, int, const char* fun, const char*, PetscErrorCode n, PetscErrorType p, const char* mess, void* ctx) {
  auto* log = static_cast<ErrorLog*>(ctx);
  if (p == PETSC_ERROR_INITIAL && log->first.empty()) log->first = std::string(mess ? mess : "") + " (in " + (fun ? fun : "?") + ")";
  return n;
}

/// Throws PetscFailure for a failed call.
class Checked {
 public:
  explicit Checked(ErrorLog& log) : log_(log) {}
  void operator()(PetscErrorCode ierr, const char* what) const {
    if (ierr == 0) return;
    const char* text = nullptr;
    PetscErrorMessage(ierr, &text, nullptr);
    std::string msg = std::string(what) + ": " + (log_.first.empty() ? (text ? text : "PETSc error") : log_.first);
    log_.first.clear();
    throw PetscFailure(msg);
  }

 private:
  ErrorLog& log_;
};

/// The option names ("-ksp_type") of a PETSc options string.
std::vector<std::string> option_names(const std::string& options) {
  std::vector<std::string> out;
  std::istringstream in(options);
  std::string tok;
  while (in >> tok)
    if (tok.size() > 1 && tok[0] == '-' && std::isalpha(static_cast<unsigned char>(tok[1]))) out.push_back(tok);
  return out;
}

/// The base of a Woodbury update on a PETSc factorization: A0^-1 by the kept factors (PCApply of
/// the preonly KSP's LU) and A0 x by MatMult, on vectors every rank holds whole (each call is
/// collective: every rank makes the same calls in the same order, as the update is replicated).
class PetscFactoredBase final : public FactoredBase {
 public:
  PetscFactoredBase(PC pc, Mat A0, std::size_t first, std::size_t local, std::size_t total) : pc_(pc), A0_(A0), first_(first), local_(local), total_(total) {
    PetscObjectReference(reinterpret_cast<PetscObject>(A0_));  // kept while the solver's A_ is rebuilt
    ok_ = MatCreateVecs(A0_, &in_, &out_) == 0 && VecScatterCreateToAll(out_, &to_all_, &all_) == 0;
    const char* type = nullptr;
    if (PCFactorGetMatSolverType(pc_, &type) == 0 && type) name_ = std::string("PETSc LU (") + type + ")";
  }
  ~PetscFactoredBase() override {
    if (to_all_) VecScatterDestroy(&to_all_);
    for (Vec* v : {&in_, &out_, &all_}) if (*v) VecDestroy(v);
    MatDestroy(&A0_);
  }
  PetscFactoredBase(const PetscFactoredBase&) = delete;
  PetscFactoredBase& operator=(const PetscFactoredBase&) = delete;

  bool usable() const { return ok_; }
  std::size_t size() const override { return total_; }
  std::string name() const override { return name_; }

  bool apply_inverse(const double* v, double* z) override {
    return load(v, 1, 0) && PCApply(pc_, in_, out_) == 0 && unload(z, 1, 0);
  }
  bool apply_inverse_block(double* X, std::size_t ld, std::size_t m) override {
    if (block_solve(X, ld, m)) return true;
    // One column at a time when the factorization takes no block of right-hand sides.
    for (std::size_t k = 0; k < m; ++k)
      if (!(load(X, ld, k) && PCApply(pc_, in_, out_) == 0 && unload(X, ld, k))) return false;
    return true;
  }
  void multiply(const double* x, double* y) const override {
    // A failed product leaves NaN: the update's residual check then refuses the solve.
    auto* self = const_cast<PetscFactoredBase*>(this);  // PETSc's vectors are work space, not state
    if (!(self->load(x, 1, 0) && MatMult(A0_, in_, out_) == 0 && self->unload(y, 1, 0))) std::fill_n(y, total_, std::nan(""));
  }

 private:
  PC pc_;
  Mat A0_;
  std::size_t first_, local_, total_;
  Vec in_ = nullptr, out_ = nullptr, all_ = nullptr;
  VecScatter to_all_ = nullptr;
  bool ok_ = false;
  std::string name_ = "PETSc LU";

  /// The m columns at once (MatMatSolve on the factors: one pass over them for the whole block),
  /// then gathered whole on every rank; false when the factorization or a call refuses.
  bool block_solve(double* X, std::size_t ld, std::size_t m) {
    Mat F = nullptr, B = nullptr, Y = nullptr;
    if (PCFactorGetMatrix(pc_, &F) != 0) return false;
    const auto lm = static_cast<PetscInt>(local_), M = static_cast<PetscInt>(total_), cols = static_cast<PetscInt>(m);
    bool ok = MatCreateDense(PETSC_COMM_WORLD, lm, PETSC_DECIDE, M, cols, nullptr, &B) == 0 &&
              MatCreateDense(PETSC_COMM_WORLD, lm, PETSC_DECIDE, M, cols, nullptr, &Y) == 0;
    PetscScalar* b = nullptr;
    PetscInt lda = 0;
    if (ok) ok = MatDenseGetLDA(B, &lda) == 0 && MatDenseGetArray(B, &b) == 0;
    if (ok) {
      for (std::size_t k = 0; k < m; ++k)
        for (std::size_t i = 0; i < local_; ++i) b[i + k * static_cast<std::size_t>(lda)] = X[(first_ + i) * ld + k];
      ok = MatDenseRestoreArray(B, &b) == 0;
    }
    PetscPushErrorHandler(PetscReturnErrorHandler, nullptr);  // a refusal here is not an error of the run
    if (ok) ok = MatMatSolve(F, B, Y) == 0;
    PetscPopErrorHandler();
    if (ok) {
      // Every rank's rows of Y (column-major, its own lda) to every rank, into X (row-major).
      const PetscScalar* y = nullptr;
      PetscInt ylda = 0;
      ok = MatDenseGetLDA(Y, &ylda) == 0 && MatDenseGetArrayRead(Y, &y) == 0;
      if (ok) {
        std::vector<double> mine(local_ * m);
        for (std::size_t k = 0; k < m; ++k)
          for (std::size_t i = 0; i < local_; ++i) mine[i * m + k] = y[i + k * static_cast<std::size_t>(ylda)];
        ok = MatDenseRestoreArrayRead(Y, &y) == 0;
        int size = 1;
        MPI_Comm_size(PETSC_COMM_WORLD, &size);
        std::vector<int> counts(static_cast<std::size_t>(size)), offsets(static_cast<std::size_t>(size) + 1, 0);
        const int count = static_cast<int>(mine.size());
        MPI_Allgather(&count, 1, MPI_INT, counts.data(), 1, MPI_INT, PETSC_COMM_WORLD);
        for (int r = 0; r < size; ++r) offsets[static_cast<std::size_t>(r) + 1] = offsets[static_cast<std::size_t>(r)] + counts[static_cast<std::size_t>(r)];
        std::vector<double> all(static_cast<std::size_t>(offsets.back()));
        MPI_Allgatherv(mine.data(), count, MPI_DOUBLE, all.data(), counts.data(), offsets.data(), MPI_DOUBLE, PETSC_COMM_WORLD);
        // The ranks' rows are consecutive in rank order: row j of the whole is all[j * m ...].
        // (X stays as it was on a failure: the caller then solves its columns one by one.)
        if (ok)
          for (std::size_t j = 0; j < total_; ++j)
            for (std::size_t k = 0; k < m; ++k) X[j * ld + k] = all[j * m + k];
      }
    }
    if (B) MatDestroy(&B);
    if (Y) MatDestroy(&Y);
    return ok;
  }

  /// in_ = the owned rows of column k of X (total_ rows, leading dimension ld).
  bool load(const double* X, std::size_t ld, std::size_t k) {
    PetscScalar* a = nullptr;
    if (VecGetArray(in_, &a) != 0) return false;
    for (std::size_t i = 0; i < local_; ++i) a[i] = X[(first_ + i) * ld + k];
    return VecRestoreArray(in_, &a) == 0;
  }
  /// Column k of X = out_, gathered whole.
  bool unload(double* X, std::size_t ld, std::size_t k) {
    if (VecScatterBegin(to_all_, out_, all_, INSERT_VALUES, SCATTER_FORWARD) != 0 ||
        VecScatterEnd(to_all_, out_, all_, INSERT_VALUES, SCATTER_FORWARD) != 0)
      return false;
    const PetscScalar* a = nullptr;
    if (VecGetArrayRead(all_, &a) != 0) return false;
    for (std::size_t i = 0; i < total_; ++i) X[i * ld + k] = a[i];
    return VecRestoreArrayRead(all_, &a) == 0;
  }
};

/// W of a Woodbury update is held whole on every rank (total dofs x rank doubles): its rank is
/// capped so that W stays within this many bytes.
constexpr double kWoodburyBytes = 1024.0 * 1024.0 * 1024.0;

/// GAMG's graph threshold for an operator with PD rows (PCGAMGSetThreshold; PETSc's default 0 for FEM rows).
constexpr double kCoupledGraphThreshold = 0.01;

// PETSc and MPI are per process by their nature: whether this process started them is the one
// piece of state that has to live beside them.
bool started_here = false;

class PetscSolver final : public SystemSolver {
 public:
  PetscSolver(const SolverParams& p, int dim, Progress& progress) : P_(p), dim_(dim), progress_(progress), check_(log_) {
    const MpiWorld w = init_petsc();
    rank_ = w.rank;
    size_ = w.size;
    user_options_ = option_names(P_.petsc_options);
    user_threshold_ = std::find(user_options_.begin(), user_options_.end(), "-pc_gamg_threshold") != user_options_.end();
  }

  ~PetscSolver() override {
    release_layout();  // the matrices too
    // The options database is the process's: take this spec's options out again.
    for (const auto& name : user_options_) PetscOptionsClearValue(nullptr, name.c_str());
  }

  std::pair<std::size_t, std::size_t> owned_nodes(std::size_t nodes) const override {
    const auto r = static_cast<std::size_t>(rank_), s = static_cast<std::size_t>(size_);
    if (bounds_.size() == s + 1 && bounds_.back() == nodes) return {bounds_[r], bounds_[r + 1]};
    return {nodes * r / s, nodes * (r + 1) / s};
  }

  void split_nodes(std::vector<std::size_t> bounds) override {  // (and drops a Woodbury update: its base has the old layout)
    bounds_ = std::move(bounds);
    // The next solve builds everything for the new local sizes, the preconditioner cold.
    release_layout();
    cold_iterations_ = -1;
    ++splits_;
  }

  int rank() const override { return rank_; }
  int ranks() const override { return size_; }

  std::optional<std::vector<Error>> solve(const OwnedRows& K, const std::vector<double>& value_of_dof, const std::vector<double>& coords,
                                          std::vector<double>& u, double fraction, SolveCounters& c, LastSolve& last) override {
    PetscPushErrorHandler(keep_message, &log_);
    struct Pop {
      ~Pop() { PetscPopErrorHandler(); }
    } pop;
    fraction_ = fraction;
    bool configuring = ksp_ == nullptr;
    try {
      build_system(K, value_of_dof, coords, u);
      if (configuring) configure();
      ++c.solves;
      if (upd_) {
        if (auto x = woodbury_solve(value_of_dof.size(), c, last)) {
          u = std::move(*x);
          for (std::size_t i = 0; i < u.size(); ++i)
            if (!std::isnan(value_of_dof[i])) u[i] = value_of_dof[i];
          return std::nullopt;
        }
        // The changed rows passed what the update takes, or it missed the tolerance: factorize this K.
        ++woodbury_refused_;
      }
      // A matrix kept for a second solve (written in place) takes its block copy: a copy costs
      // about 15 products of A, so a matrix solved once (the cold solve, a switch that builds A
      // anew) is left without one.
      // The split operator from the first solve of its rows: the ranks are balanced for its
      // products, not for A's (whose PD rows hold three times the entries).
      if (block_operator_wanted() && P_.split_dilatation && K.split.present) {
        if (!S_) build_split_operator(K.split);
        if (B_) check_(MatDestroy(&B_), "MatDestroy");
      } else if (!a_built_ && block_operator_wanted() && !B_) {
        build_block_operator();
      }
      if (S_) set_split_masks(value_of_dof);
      // Factors of an older K do not solve this one (preonly): factorize again at once.
      if (!configuring && factorization_) ++rebuilds_;
      // A hierarchy built for FEM rows alone does not serve the coupled operator the PD seed
      // brings (twice the non-zeros, PD rows reaching 2 delta): build one for it.
      const bool new_kind = !configuring && !factorization_ && K.has_pd_rows != pc_has_pd_rows_;
      if (new_kind) ++rebuilds_;
      bool reused = !configuring && !factorization_ && !new_kind;
      // A is read by a new hierarchy, and by the iterations when they run on it.
      if (!reused || !S_) flush_stale_rows();
      check_(KSPSetOperators(ksp_, current_operator(), A_), "KSPSetOperators");
      check_(KSPSetReusePreconditioner(ksp_, reused ? PETSC_TRUE : PETSC_FALSE), "KSPSetReusePreconditioner");
      if (!reused) set_graph_threshold(K.has_pd_rows);
      auto attempt = run_ksp(c, configuring);
      configuring = false;
      const bool poor = attempt.reason < 0 || !(attempt.residual <= P_.tolerance) ||
                        (cold_iterations_ >= 0 && attempt.iterations > P_.rebuild_factor * std::max(cold_iterations_, 1));
      if (reused && poor) {
        // The old hierarchy no longer fits this K: build a new one and solve again from the warm start.
        ++rebuilds_;
        check_(VecCopy(warm_, x_), "VecCopy");
        flush_stale_rows();
        check_(KSPSetReusePreconditioner(ksp_, PETSC_FALSE), "KSPSetReusePreconditioner");
        set_graph_threshold(K.has_pd_rows);
        attempt = run_ksp(c, false);
        reused = false;
      }
      if (!reused) cold_iterations_ = attempt.iterations;
      last.residual = attempt.residual;
      last.iterations = attempt.iterations;
      worst_residual_ = std::max(worst_residual_, attempt.residual);
      c.worst_residual = std::max(c.worst_residual, attempt.residual);
      if (attempt.reason == KSP_DIVERGED_PC_FAILED) {
        // The preconditioner itself failed (a factorization out of memory, a zero pivot): no
        // iteration limit helps, so say what failed.
        PC pc = nullptr;
        PCFailedReason why = PC_NOERROR;
        check_(KSPGetPC(ksp_, &pc), "KSPGetPC");
        check_(PCGetFailedReason(pc, &why), "PCGetFailedReason");
        return std::vector<Error>{{"/solver", "PETSc " + ksp_description() + ": the preconditioner failed (" + PCFailedReasons[why] +
                                                  (why == PC_FACTOR_OUTMEMORY ? ": the factorization does not fit in memory" : "") +
                                                  "); choose another solver.petsc_options",
                                   ErrorKind::numerical}};
      }
      if (attempt.reason < 0 || !(attempt.residual <= P_.tolerance))
        return std::vector<Error>{{"/solver", "PETSc " + ksp_description() + " did not reach the tolerance " + format_number(P_.tolerance) +
                                                  ": " + KSPConvergedReasons[attempt.reason] + " after " + std::to_string(attempt.iterations) +
                                                  " iterations, true relative residual " + format_number(attempt.residual) +
                                                  " (raise solver.max_iterations or choose another solver.petsc_options)",
                                   ErrorKind::numerical}};
      if (factorization_ && P_.update == UpdateMode::woodbury) start_woodbury(value_of_dof.size());
      u = gather(x_, value_of_dof.size());
      // The prescribed values exactly (the Dirichlet rows are solved to the tolerance only).
      for (std::size_t i = 0; i < u.size(); ++i)
        if (!std::isnan(value_of_dof[i])) u[i] = value_of_dof[i];
      return std::nullopt;
    } catch (const PetscFailure& e) {
      if (progress_.cancel_requested()) return std::vector<Error>{{"", "cancelled", ErrorKind::cancelled}};
      // Options that PETSc refuses or cannot set up are the spec's fault; anything later is numerical.
      const bool options_fault = configuring_failed_ || (!P_.petsc_options.empty() && first_setup_pending_);
      return std::vector<Error>{{options_fault ? "/solver/petsc_options" : "/solver", e.what(),
                                 options_fault ? ErrorKind::invalid_spec : ErrorKind::numerical}};
    }
  }

  bool owned_product(const std::vector<double>& u, std::vector<double>& out) override {
    if (!S_) return false;
    PetscScalar* a = nullptr;
    check_(VecGetArray(r_, &a), "VecGetArray");
    for (std::size_t i = 0; i + 1 < rows_.ptr.size(); ++i) a[i] = u[first_dof_ + i];
    check_(VecRestoreArray(r_, &a), "VecRestoreArray");
    check_(split_product(this, r_, f_), "split_product");
    const PetscScalar* f = nullptr;
    check_(VecGetArrayRead(f_, &f), "VecGetArrayRead");
    out.assign(f, f + (rows_.ptr.size() - 1));
    check_(VecRestoreArrayRead(f_, &f), "VecRestoreArrayRead");
    ++split_reactions_;
    return true;
  }

  std::vector<double> all_gather(const std::vector<double>& mine, std::size_t total) override {
    Vec v = nullptr;
    VecCreateMPI(PETSC_COMM_WORLD, static_cast<PetscInt>(mine.size()), static_cast<PetscInt>(total), &v);
    PetscScalar* a = nullptr;
    VecGetArray(v, &a);
    std::copy(mine.begin(), mine.end(), a);
    VecRestoreArray(v, &a);
    auto out = gather(v, total);
    VecDestroy(&v);
    return out;
  }

  std::vector<double> concatenate(const std::vector<double>& mine) override { return all_gather_v(mine, MPI_DOUBLE); }

  long long sum(long long mine) override {
    long long total = 0;
    MPI_Allreduce(&mine, &total, 1, MPI_LONG_LONG, MPI_SUM, PETSC_COMM_WORLD);
    return total;
  }

  std::vector<double> sum(const std::vector<double>& mine) override {
    std::vector<double> total(mine.size(), 0.0);
    MPI_Allreduce(mine.data(), total.data(), static_cast<int>(mine.size()), MPI_DOUBLE, MPI_SUM, PETSC_COMM_WORLD);
    return total;
  }

  std::string name() const override {
    return "PETSc " + std::to_string(PETSC_VERSION_MAJOR) + "." + std::to_string(PETSC_VERSION_MINOR) + "." +
           std::to_string(PETSC_VERSION_SUBMINOR) + " " + ksp_description() + " on " + std::to_string(size_) +
           " MPI rank" + (size_ == 1 ? "" : "s") + (P_.petsc_options.empty() ? "" : " (solver.petsc_options \"" + P_.petsc_options + "\")") +
           (factorization_ && P_.update == UpdateMode::woodbury
                ? "; changes of K: Woodbury row updates of the kept factors (at most " + std::to_string(woodbury_rank_cap_) + " rows)"
                : "; changes of K: the last preconditioner reused, rebuilt past " + format_number(P_.rebuild_factor) + "x the cold iterations");
  }

  nlohmann::json numerics() const override {
    return {{"ranks", size_},
            {"ksp", ksp_type_},
            {"pc", pc_type_},
            {"tolerance", P_.tolerance},
            {"worst_residual", worst_residual_},
            {"pc_setups", setups_},
            {"pc_rebuilds", rebuilds_},
            {"pc_setup_s", setup_s_},
            {"ksp_solve_s", solve_s_},
            {"cold_iterations", cold_iterations_},
            {"rank_splits", splits_},
            {"update", factorization_ && P_.update == UpdateMode::woodbury ? "woodbury" : "reuse"},
            {"woodbury_solves", woodbury_solves_},
            {"woodbury_refused", woodbury_refused_},
            {"woodbury_rank_cap", woodbury_rank_cap_},
            {"updates_in_place", updates_in_place_},
            {"gamg_threshold", pc_type_ != PCGAMG     ? nlohmann::json(nullptr)
                               : user_threshold_ ? nlohmann::json("solver.petsc_options")
                                                 : nlohmann::json(graph_threshold_)},
            {"rows_updated_in_place", rows_updated_},
            {"updates_of_changed_rows", updates_of_changed_rows_},
            {"deferred_row_flushes", stale_flushes_},
            {"split_diagonal_updates", split_diagonal_updates_},
            {"split_reactions", split_reactions_},
            {"explicit_restrictions", explicit_restrictions_},
            {"operator", split_builds_ > 0 ? "split" : block_builds_ > 0 ? "baij" : "aij"},
            {"split_operator_builds", split_builds_},
            {"split_operator_s", split_build_s_},
            {"split_operator_updates", split_updates_},
            {"split_operator_solves", split_operator_solves_},
            {"split_theta_ghosts", split_theta_ghosts_},
            {"split_repeated_rows", repeated_rows_},
            {"split_row_kinds", row_kinds_},
            {"split_repeated_rows_last", repeated_rows_now_},
            {"block_operator_builds", block_builds_},
            {"block_operator_s", block_build_s_},
            {"block_operator_solves", block_operator_solves_},
            {"finest_level_on_outer_solves", finest_level_on_outer_solves_},
            {"finest_level_pointings", finest_level_pointings_},
            {"dirichlet_scale", P_.dirichlet_scale == DirichletScale::one ? "one" : "diagonal"}};
  }

 private:
  struct Attempt {
    int iterations = 0;
    KSPConvergedReason reason = KSP_CONVERGED_ITERATING;
    double residual = 0.0;
  };

  const SolverParams P_;
  const int dim_;
  Progress& progress_;
  ErrorLog log_;
  Checked check_;
  int rank_ = 0, size_ = 1;
  std::vector<std::string> user_options_;
  KSP ksp_ = nullptr;
  Mat A_ = nullptr;
  // A's copy in block CSR (BAIJ, bs = dim), made once A is kept for a second solve: the operator
  // of the Krylov products and of a multigrid's finest-level smoother and residual
  // (finest_level_on_current_operator; 6 of an iteration's products here). BAIJ reads one column
  // index per block; GAMG builds its hierarchy from AIJ only, so A_ stays the Pmat.
  Mat B_ = nullptr;
  Vec x_ = nullptr, b_ = nullptr, r_ = nullptr, warm_ = nullptr, all_ = nullptr;
  VecScatter to_all_ = nullptr;
  std::string ksp_type_, pc_type_;
  int cold_iterations_ = -1, setups_ = 0, rebuilds_ = 0, splits_ = 0;
  std::vector<std::size_t> bounds_;  // split_nodes: rank r owns nodes [bounds_[r], bounds_[r+1])
  double worst_residual_ = 0.0, setup_s_ = 0.0, solve_s_ = 0.0, fraction_ = 0.0;
  bool configuring_failed_ = false, first_setup_pending_ = true;
  bool factorization_ = false;  // the KSP is preonly + LU: its factors solve only the K they were made of
  /// The rows of the system (Dirichlet rows included) as built for PETSc, this rank's part.
  struct SystemRows {
    std::vector<PetscInt> ptr{0}, cols;
    std::vector<PetscScalar> vals;
  };
  SystemRows rows_, base_rows_;  // the current system; the one the kept factors are of
  std::vector<PetscScalar> rhs_;  // b on the owned rows, for constraints_
  std::vector<double> constraints_;  // value_of_dof of the system (NaN: free)
  std::size_t first_dof_ = 0;
  std::unique_ptr<PetscFactoredBase> base_;
  std::unique_ptr<WoodburyRowUpdate> upd_;
  int woodbury_solves_ = 0, woodbury_refused_ = 0, woodbury_rank_cap_ = 0;
  long long updates_in_place_ = 0, rows_updated_ = 0;  // changes of K written into the kept A
  long long updates_of_changed_rows_ = 0;  // of those, built from K's changed rows alone
  bool a_built_ = false;  // the last build_system built A anew (else wrote into the kept A)
  int block_builds_ = 0;  // B_ built (at the first solve that writes into a kept A)
  // solver.split_dilatation: the iterations' operator as L + H G (build_split_operator), in place of B_.
  Mat L_ = nullptr, G_ = nullptr, H_ = nullptr, S_ = nullptr;
  Vec z_ = nullptr, theta_ = nullptr, free_ = nullptr, dscale_ = nullptr;
  // The system's diagonal (the split operator's MATOP_GET_DIAGONAL), kept with the rows.
  Vec diag_ = nullptr;
  Vec f_ = nullptr;  // owned_product's K u
  long long split_reactions_ = 0;  // F = K u from the split operator (owned_product)
  int explicit_restrictions_ = 0;  // hierarchies given their finest restriction as a matrix
  // Rows of rows_ that A does not hold yet (written while S_ ran the iterations): flush_stale_rows.
  std::vector<std::size_t> stale_rows_;
  std::vector<char> stale_;
  int stale_flushes_ = 0;
  long long split_diagonal_updates_ = 0;  // rows whose diagonal diag_ took at a change in place

  // On several ranks: H's ghost dilatations and the scatter that fills them; views of the owned parts.
  Vec theta_ghost_ = nullptr, theta_local_ = nullptr, y_local_ = nullptr;
  VecScatter theta_to_ghost_ = nullptr;
  // L's products: its owned block from the repeated rows, its off-rank columns' values by this scatter.
  RepeatedBlockRows repeated_;
  Vec z_ghost_ = nullptr;
  VecScatter z_to_ghost_ = nullptr;
  long long repeated_rows_ = 0, row_kinds_ = 0;  // at the split's build
  long long repeated_rows_now_ = 0;  // after the last change in place
  long long split_theta_ghosts_ = 0;
  PetscLogEvent split_event_ = 0;  // -log_view's "SplitMult": split_mult
  int split_builds_ = 0;
  long long split_updates_ = 0;
  double split_build_s_ = 0.0;
  int finest_level_pointings_ = 0;  // a kept hierarchy's finest level given the current operator
  int block_operator_solves_ = 0;  // solves whose Krylov products ran on B_
  int split_operator_solves_ = 0;  // ... on S_
  int finest_level_on_outer_solves_ = 0;  // of those, the ones whose finest smoother multiplied with the same operator
  double block_build_s_ = 0.0;
  bool pc_has_pd_rows_ = false;  // the kind of operator the current hierarchy was built for
  bool user_threshold_ = false;  // solver.petsc_options sets -pc_gamg_threshold: it stands
  double graph_threshold_ = 0.0;

  /// GAMG's graph threshold for the next hierarchy, unless solver.petsc_options sets one: 0.01 for
  /// a coupled operator, whose PD rows hold hundreds of weak couplings each (dropping those below
  /// 1 % of sqrt(a_ii a_jj) from the aggregation graph halves the iterations of the full
  /// Brokenshire model: 49 -> 29 cold, 29 -> 15 per break event, docs/benchmarks.md); PETSc's 0 for
  /// FEM rows alone, where 0.01 only makes the setup dearer.
  void set_graph_threshold(bool has_pd_rows) {
    pc_has_pd_rows_ = has_pd_rows;
    if (user_threshold_) return;
    PC pc = nullptr;
    check_(KSPGetPC(ksp_, &pc), "KSPGetPC");
    PetscReal v = has_pd_rows ? kCoupledGraphThreshold : 0.0;
    check_(PCGAMGSetThreshold(pc, &v, 1), "PCGAMGSetThreshold");  // no-op for other preconditioners
    graph_threshold_ = v;
  }

  /// Frees what is sized by the row layout: the KSP (and its preconditioner), the vectors and the
  /// gather scatter, and the matrix.
  void release_layout() {
    upd_.reset();
    base_.reset();  // before the KSP: it applies the KSP's preconditioner
    if (ksp_) KSPDestroy(&ksp_);
    if (A_) MatDestroy(&A_);
    if (B_) MatDestroy(&B_);
    release_split();
    for (Vec* v : {&x_, &b_, &r_, &warm_, &all_}) if (*v) VecDestroy(v);
    stale_rows_.clear();
    stale_.clear();
    if (to_all_) VecScatterDestroy(&to_all_);
  }

  std::string ksp_description() const { return ksp_type_.empty() ? std::string("KSP") : ksp_type_ + " + " + pc_type_; }

  /// Row i of the system from row i of K, appended to cols and vals; returns its right-hand side.
  /// A prescribed dof's row is s u_i = s v (s: 1 or |K_ii|); a free row keeps its free columns and
  /// moves the prescribed ones to the right-hand side (as MatZeroRowsColumns would).
  double system_row(const OwnedRows& K, std::size_t i, const std::vector<double>& value_of_dof, std::vector<PetscInt>& cols,
                    std::vector<PetscScalar>& vals) const {
    const std::size_t g = K.first_dof + i;
    const double v = value_of_dof[g];
    if (!std::isnan(v)) {
      double s = 1.0;
      if (P_.dirichlet_scale == DirichletScale::diagonal) {
        s = 0.0;
        for (int t = K.ptr[i]; t < K.ptr[i + 1]; ++t)
          if (static_cast<std::size_t>(K.cols[static_cast<std::size_t>(t)]) == g) s = std::fabs(K.vals[static_cast<std::size_t>(t)]);
        if (!(s > 0.0)) s = 1.0;
      }
      cols.push_back(static_cast<PetscInt>(g));
      vals.push_back(s);
      return s * v;
    }
    double rhs = 0.0;
    for (int t = K.ptr[i]; t < K.ptr[i + 1]; ++t) {
      const auto j = static_cast<std::size_t>(K.cols[static_cast<std::size_t>(t)]);
      const double kv = K.vals[static_cast<std::size_t>(t)];
      if (std::isnan(value_of_dof[j])) {
        cols.push_back(static_cast<PetscInt>(j));
        vals.push_back(kv);
      } else {
        rhs -= kv * value_of_dof[j];
      }
    }
    return rhs;
  }

  /// Writes system row i (cols c, values v, len entries, within the pattern of rows_ row i) into
  /// rows_ and, where a value differs, into A: zeros where the row has no entry.
  void write_row(std::size_t i, const PetscInt* c, const PetscScalar* v, PetscInt len) {
    const PetscInt* kc = rows_.cols.data() + rows_.ptr[i];
    PetscScalar* kv = rows_.vals.data() + rows_.ptr[i];
    const PetscInt klen = rows_.ptr[i + 1] - rows_.ptr[i];
    bool changed = false;
    for (PetscInt a = 0, k = 0; k < klen; ++k) {
      const PetscScalar x = a < len && c[a] == kc[k] ? v[a++] : 0.0;
      if (x != kv[k]) {
        kv[k] = x;
        changed = true;
      }
    }
    if (!changed) return;
    ++rows_updated_;
    const auto row = static_cast<PetscInt>(first_dof_ + i);
    if (S_) {
      // The split operator runs the iterations and the smoother's Jacobi (its diagonal): A, read
      // only by a new hierarchy, takes the row when one is built (flush_stale_rows).
      if (!stale_[i]) {
        stale_[i] = 1;
        stale_rows_.push_back(i);
      }
      set_split_diagonal(i);
      ++split_diagonal_updates_;
      return;
    }
    check_(MatSetValues(A_, 1, &row, klen, kc, kv, INSERT_VALUES), "MatSetValues");
    if (B_) check_(MatSetValues(B_, 1, &row, klen, kc, kv, INSERT_VALUES), "MatSetValues");
  }

  /// A and B take their written rows (collective; with the split operator there are none).
  void assemble_updates() {
    if (S_) return;
    for (Mat M : {A_, B_}) {
      if (!M) continue;
      check_(MatAssemblyBegin(M, MAT_FINAL_ASSEMBLY), "MatAssemblyBegin");
      check_(MatAssemblyEnd(M, MAT_FINAL_ASSEMBLY), "MatAssemblyEnd");
    }
  }

  /// A takes the rows written while the split operator ran the iterations (collective).
  void flush_stale_rows() {
    int any = stale_rows_.empty() ? 0 : 1;
    MPI_Allreduce(MPI_IN_PLACE, &any, 1, MPI_INT, MPI_LOR, PETSC_COMM_WORLD);
    if (!any) return;
    for (std::size_t i : stale_rows_) {
      const auto row = static_cast<PetscInt>(first_dof_ + i);
      const PetscInt b = rows_.ptr[i], len = rows_.ptr[i + 1] - b;
      check_(MatSetValues(A_, 1, &row, len, rows_.cols.data() + b, rows_.vals.data() + b, INSERT_VALUES), "MatSetValues");
      stale_[i] = 0;
    }
    stale_rows_.clear();
    check_(MatAssemblyBegin(A_, MAT_FINAL_ASSEMBLY), "MatAssemblyBegin");
    check_(MatAssemblyEnd(A_, MAT_FINAL_ASSEMBLY), "MatAssemblyEnd");
    ++stale_flushes_;
  }

  /// diag_[i] = the diagonal of system row i (rows_), the split operator's diagonal.
  void set_split_diagonal(std::size_t i) {
    const auto g = static_cast<PetscInt>(first_dof_ + i);
    PetscScalar d = 0.0;
    for (PetscInt t = rows_.ptr[i]; t < rows_.ptr[i + 1]; ++t)
      if (rows_.cols[static_cast<std::size_t>(t)] == g) d = rows_.vals[static_cast<std::size_t>(t)];
    check_(VecSetValue(diag_, g, d, INSERT_VALUES), "VecSetValue");
  }

  /// A multigrid preconditioner's finest level smooths and takes its residual with the current
  /// operator (current_operator: the split one, the BAIJ copy or A). PCMG gives that level the outer operator only when
  /// it is set up, and a kept hierarchy is not: without this the level's 5 products per iteration
  /// stayed on the AIJ matrix the hierarchy was built with (-ksp_view after a break: the finest
  /// smoother "mpiaij" beside an "mpibaij" outer operator), and on an older A once A is built anew
  /// under a kept hierarchy. Pointing the level at a new operator costs one Chebyshev eigenvalue
  /// estimate (about 10 of its products).
  void finest_level_on_current_operator(PC pc) {
    KSP smoother = finest_smoother(pc);
    if (!smoother) return;
    // The split operator gives its own diagonal (MATOP_GET_DIAGONAL): A may hold older rows.
    Mat op = current_operator(), amat = nullptr, pmat = nullptr, want = S_ ? S_ : A_;
    check_(KSPGetOperators(smoother, &amat, &pmat), "KSPGetOperators");
    if (amat == op && pmat == want) return;
    check_(KSPSetOperators(smoother, op, want), "KSPSetOperators");
    PetscInt levels = 0;
    check_(PCMGGetLevels(pc, &levels), "PCMGGetLevels");
    check_(PCMGSetResidual(pc, levels - 1, PCMGResidualDefault, op), "PCMGSetResidual");
    ++finest_level_pointings_;
  }

  /// The finest level's restriction as P^T stored (PCMG otherwise restricts with P's transpose
  /// product, which scatters into the coarse vector): on the full Brokenshire model a break event's
  /// re-solve took about 4 % less (docs/benchmarks.md). A new hierarchy resets its levels, and
  /// this follows each one.
  void explicit_restriction(PC pc) {
    if (!finest_smoother(pc)) return;  // not a multigrid, or one level
    PetscInt levels = 0;
    check_(PCMGGetLevels(pc, &levels), "PCMGGetLevels");
    Mat P = nullptr, R = nullptr;
    check_(PCMGGetInterpolation(pc, levels - 1, &P), "PCMGGetInterpolation");
    check_(MatTranspose(P, MAT_INITIAL_MATRIX, &R), "MatTranspose");
    check_(PCMGSetRestriction(pc, levels - 1, R), "PCMGSetRestriction");
    check_(MatDestroy(&R), "MatDestroy");
    ++explicit_restrictions_;
  }

  /// The smoother of a multigrid's finest level (nullptr: not a multigrid, or a single level,
  /// which is the coarse solve alone).
  KSP finest_smoother(PC pc) {
    PetscBool mg = PETSC_FALSE;
    check_(PetscObjectTypeCompareAny(reinterpret_cast<PetscObject>(pc), &mg, PCMG, PCGAMG, PCML, ""), "PetscObjectTypeCompareAny");
    if (!mg) return nullptr;
    PetscInt levels = 0;
    check_(PCMGGetLevels(pc, &levels), "PCMGGetLevels");
    if (levels < 2) return nullptr;
    KSP smoother = nullptr;
    check_(PCMGGetSmoother(pc, levels - 1, &smoother), "PCMGGetSmoother");
    return smoother;
  }

  /// A Krylov method's products run on a copy of A (solver.block_operator: B_, or S_ with
  /// solver.split_dilatation); a factorization (preonly) makes none.
  bool block_operator_wanted() {
    if (!P_.block_operator || dim_ < 2 || factorization_) return false;
    PetscBool preonly = PETSC_FALSE;
    check_(PetscObjectTypeCompare(reinterpret_cast<PetscObject>(ksp_), KSPPREONLY, &preonly), "PetscObjectTypeCompare");
    return !preonly;
  }

  /// B_ from rows_: each node's dim rows become one block row over the union of their blocks'
  /// columns (a prescribed dof's row, diagonal only, and the free rows' moved columns leave zeros in
  /// their blocks). Its products are A's terms, summed block by block (A's to rounding).
  void build_block_operator() {
    const auto t0 = Clock::now();
    B_ = block_matrix(rows_.ptr.data(), rows_.cols.data(), rows_.vals.data(), rows_.ptr.size() - 1);
    ++block_builds_;
    block_build_s_ += seconds_since(t0);
  }

  /// The owned rows (CSR with ascending columns, n = the owned dofs, A's layout) as a BAIJ
  /// matrix, bs = dim, later row updates within its blocks only.
  template <class Index>
  Mat block_matrix(const Index* rptr, const Index* rcols, const double* rvals, std::size_t n) {
    const auto bs = static_cast<PetscInt>(dim_);
    const auto ubs = static_cast<std::size_t>(bs);
    const std::size_t nb = n / ubs;
    PetscInt M = 0;
    check_(MatGetSize(A_, &M, nullptr), "MatGetSize");
    // The block columns of block row I, ascending, into `blocks` (seen[c] == I: already there).
    std::vector<PetscInt> seen(static_cast<std::size_t>(M / bs), -1), blocks;
    auto block_columns = [&](std::size_t I) {
      blocks.clear();
      for (std::size_t i = I * ubs; i < (I + 1) * ubs; ++i)
        for (Index t = rptr[i]; t < rptr[i + 1]; ++t) {
          const PetscInt c = static_cast<PetscInt>(rcols[static_cast<std::size_t>(t)]) / bs;
          if (seen[static_cast<std::size_t>(c)] != static_cast<PetscInt>(I)) {
            seen[static_cast<std::size_t>(c)] = static_cast<PetscInt>(I);
            blocks.push_back(c);
          }
        }
      if (!std::is_sorted(blocks.begin(), blocks.end())) std::sort(blocks.begin(), blocks.end());
    };
    // Every block row's block columns (bj from bi), and the exact preallocation: blocks in the
    // owned columns and the others.
    PetscInt c0 = 0, c1 = 0;
    check_(MatGetOwnershipRangeColumn(A_, &c0, &c1), "MatGetOwnershipRangeColumn");
    std::vector<PetscInt> bi(nb + 1, 0), bj, d_nnz(nb, 0), o_nnz(nb, 0);
    bj.reserve(static_cast<std::size_t>(rptr[n] - rptr[0]) / (ubs * ubs));
    for (std::size_t I = 0; I < nb; ++I) {
      block_columns(I);
      for (PetscInt c : blocks) ++(c * bs >= c0 && c * bs < c1 ? d_nnz : o_nnz)[I];
      bj.insert(bj.end(), blocks.begin(), blocks.end());
      bi[I + 1] = static_cast<PetscInt>(bj.size());
    }
    PetscInt m = 0;
    check_(MatGetLocalSize(A_, &m, nullptr), "MatGetLocalSize");
    Mat B = nullptr;
    check_(MatCreate(PETSC_COMM_WORLD, &B), "MatCreate");
    check_(MatSetSizes(B, m, m, M, M), "MatSetSizes");
    check_(MatSetBlockSize(B, bs), "MatSetBlockSize");
    check_(MatSetType(B, MATBAIJ), "MatSetType");
    check_(MatXAIJSetPreallocation(B, bs, d_nnz.data(), o_nnz.data(), nullptr, nullptr), "MatXAIJSetPreallocation");
    // A block row at a time, its blocks column-oriented (v[block][column][row]: PETSc inserts
    // row-oriented blocks only one at a time); row updates after are row-oriented again.
    check_(MatSetOption(B, MAT_ROW_ORIENTED, PETSC_FALSE), "MatSetOption");
    check_(MatSetOption(B, MAT_NO_OFF_PROC_ENTRIES, PETSC_TRUE), "MatSetOption");  // every rank sets its own rows
    std::vector<PetscScalar> bv;
    for (std::size_t I = 0; I < nb; ++I) {
      const PetscInt* b0 = bj.data() + bi[I];
      const PetscInt nblocks = bi[I + 1] - bi[I];
      bv.assign(static_cast<std::size_t>(nblocks) * ubs * ubs, 0.0);
      for (std::size_t r = 0; r < ubs; ++r) {
        const std::size_t i = I * ubs + r;
        const PetscInt* b = b0;
        for (Index t = rptr[i]; t < rptr[i + 1]; ++t) {
          const auto col = static_cast<PetscInt>(rcols[static_cast<std::size_t>(t)]);
          while (*b < col / bs) ++b;  // the row's columns ascend, and so do its blocks
          const auto k = static_cast<std::size_t>(b - b0);
          bv[(k * ubs + static_cast<std::size_t>(col % bs)) * ubs + r] = rvals[static_cast<std::size_t>(t)];
        }
      }
      const auto row = static_cast<PetscInt>(first_dof_ / ubs + I);
      check_(MatSetValuesBlocked(B, 1, &row, nblocks, b0, bv.data(), INSERT_VALUES), "MatSetValuesBlocked");
    }
    check_(MatAssemblyBegin(B, MAT_FINAL_ASSEMBLY), "MatAssemblyBegin");
    check_(MatAssemblyEnd(B, MAT_FINAL_ASSEMBLY), "MatAssemblyEnd");
    check_(MatSetOption(B, MAT_ROW_ORIENTED, PETSC_TRUE), "MatSetOption");
    check_(MatSetOption(B, MAT_NEW_NONZERO_LOCATION_ERR, PETSC_TRUE), "MatSetOption");
    return B;
  }

  /// A scalar AIJ matrix from owned CSR rows (global column indices; m x n local, M x N global).
  Mat aij_matrix(const std::vector<int>& ptr, const std::vector<int>& cols, const std::vector<double>& vals, PetscInt m, PetscInt n, PetscInt M,
                 PetscInt N) {
    const std::vector<PetscInt> p(ptr.begin(), ptr.end()), c(cols.begin(), cols.end());
    Mat X = nullptr;
    check_(MatCreate(PETSC_COMM_WORLD, &X), "MatCreate");
    check_(MatSetSizes(X, m, n, M, N), "MatSetSizes");
    check_(MatSetType(X, MATAIJ), "MatSetType");
    check_(MatSeqAIJSetPreallocationCSR(X, p.data(), c.data(), vals.data()), "MatSeqAIJSetPreallocationCSR");
    check_(MatMPIAIJSetPreallocationCSR(X, p.data(), c.data(), vals.data()), "MatMPIAIJSetPreallocationCSR");
    check_(MatSetOption(X, MAT_NEW_NONZERO_LOCATION_ERR, PETSC_TRUE), "MatSetOption");
    check_(MatSetOption(X, MAT_NO_OFF_PROC_ENTRIES, PETSC_TRUE), "MatSetOption");
    return X;
  }

  /// The operator of the iterations as K = L + H G (solver.split_dilatation): L in BAIJ, G (the
  /// dilatation of each node) and H (each row's weights on them) in AIJ, applied by split_mult.
  /// A state-based PD row's 2 delta reach is H G: its products read the dilatations' terms once
  /// instead of every row's expansion of them (on the full Brokenshire model L + H + G hold 54 M
  /// entries against K's 82 M, docs/benchmarks.md).
  void build_split_operator(const SplitRows& sp) {
    const auto t0 = Clock::now();
    const std::size_t n = rows_.ptr.size() - 1;
    PetscInt M = 0;
    check_(MatGetSize(A_, &M, nullptr), "MatGetSize");
    const auto m = static_cast<PetscInt>(n), d = static_cast<PetscInt>(dim_);
    L_ = block_matrix(sp.l_ptr.data(), sp.l_cols.data(), sp.l_vals.data(), n);
    build_repeated_rows();
    G_ = aij_matrix(sp.g_ptr, sp.g_cols, sp.g_vals, m / d, m, M / d, M);
    H_ = aij_matrix(sp.h_ptr, sp.h_cols, sp.h_vals, m, m / d, M, M / d);
    for (Mat X : {G_, H_}) {
      check_(MatAssemblyBegin(X, MAT_FINAL_ASSEMBLY), "MatAssemblyBegin");
      check_(MatAssemblyEnd(X, MAT_FINAL_ASSEMBLY), "MatAssemblyEnd");
    }
    check_(MatCreateVecs(G_, nullptr, &theta_), "MatCreateVecs");
    for (Vec* v : {&z_, &free_, &dscale_, &f_}) check_(VecDuplicate(x_, v), "VecDuplicate");
    if (size_ > 1) {
      // H's ghost dilatations, gathered by a scatter of our own so that it runs during L's
      // product (split_mult). H's off-diagonal part keeps its columns: a break writes over
      // existing entries only (MAT_NEW_NONZERO_LOCATION_ERR), so garray and this scatter stand.
      Mat Hd = nullptr, Ho = nullptr;
      const PetscInt* garray = nullptr;
      check_(MatMPIAIJGetSeqAIJ(H_, &Hd, &Ho, &garray), "MatMPIAIJGetSeqAIJ");
      PetscInt ghosts = 0;
      check_(MatGetSize(Ho, nullptr, &ghosts), "MatGetSize");
      IS from = nullptr;
      check_(ISCreateGeneral(PETSC_COMM_SELF, ghosts, garray, PETSC_COPY_VALUES, &from), "ISCreateGeneral");
      check_(VecCreateSeq(PETSC_COMM_SELF, ghosts, &theta_ghost_), "VecCreateSeq");
      check_(VecScatterCreate(theta_, from, theta_ghost_, nullptr, &theta_to_ghost_), "VecScatterCreate");
      check_(ISDestroy(&from), "ISDestroy");
      check_(VecCreateSeqWithArray(PETSC_COMM_SELF, 1, m / d, nullptr, &theta_local_), "VecCreateSeqWithArray");
      check_(VecCreateSeqWithArray(PETSC_COMM_SELF, 1, m, nullptr, &y_local_), "VecCreateSeqWithArray");
      split_theta_ghosts_ = static_cast<long long>(ghosts);
    }
    if (!split_event_) check_(PetscLogEventRegister("SplitMult", MAT_CLASSID, &split_event_), "PetscLogEventRegister");
    check_(MatCreateShell(PETSC_COMM_WORLD, m, m, M, M, this, &S_), "MatCreateShell");
    check_(MatShellSetOperation(S_, MATOP_MULT, reinterpret_cast<void (*)(void)>(split_mult)), "MatShellSetOperation");
    check_(MatShellSetOperation(S_, MATOP_GET_DIAGONAL, reinterpret_cast<void (*)(void)>(split_diagonal)), "MatShellSetOperation");
    check_(VecDuplicate(x_, &diag_), "VecDuplicate");
    for (std::size_t i = 0; i < n; ++i) set_split_diagonal(i);
    finish_split_diagonal();
    if (stale_.size() != n) stale_.assign(n, 0);
    ++split_builds_;
    split_build_s_ += seconds_since(t0);
  }

  /// L's owned block (L itself on one rank) and, on several ranks, its off-rank block columns
  /// (garray, ascending) and their block.
  struct LocalBlocks {
    Mat own = nullptr, off = nullptr;
    const PetscInt* garray = nullptr;
  };
  LocalBlocks l_blocks() {
    LocalBlocks b;
    if (size_ == 1) b.own = L_;
    else check_(MatMPIBAIJGetSeqBAIJ(L_, &b.own, &b.off, &b.garray), "MatMPIBAIJGetSeqBAIJ");
    return b;
  }

  /// f(block rows, ia, ja, values) on a SeqBAIJ matrix's own arrays (block CSR, no copy).
  template <class F>
  void with_block_csr(Mat X, F f) {
    PetscInt mb = 0;
    const PetscInt *ia = nullptr, *ja = nullptr;
    PetscBool done = PETSC_FALSE;
    check_(MatGetRowIJ(X, 0, PETSC_FALSE, PETSC_TRUE, &mb, &ia, &ja, &done), "MatGetRowIJ");
    PetscScalar* a = nullptr;
    check_(MatSeqBAIJGetArray(X, &a), "MatSeqBAIJGetArray");
    f(mb, ia, ja, a);
    check_(MatSeqBAIJRestoreArray(X, &a), "MatSeqBAIJRestoreArray");
    check_(MatRestoreRowIJ(X, 0, PETSC_FALSE, PETSC_TRUE, &mb, &ia, &ja, &done), "MatRestoreRowIJ");
  }

  /// The repeated rows of L's owned block (repeated_block_rows.hpp) and, on several ranks, the
  /// scatter of its off-rank columns' values (L's products run in split_mult, not MatMult).
  void build_repeated_rows() {
    const LocalBlocks b = l_blocks();
    with_block_csr(b.own, [&](PetscInt mb, const PetscInt* ia, const PetscInt* ja, const PetscScalar* a) {
      repeated_.build(static_cast<int>(mb), 0, static_cast<int>(mb), ia, ja, a);
    });
    long long counts[2] = {static_cast<long long>(repeated_.shared_rows()), static_cast<long long>(repeated_.rows())};
    MPI_Allreduce(MPI_IN_PLACE, counts, 2, MPI_LONG_LONG, MPI_SUM, PETSC_COMM_WORLD);
    repeated_rows_ = counts[0];
    repeated_rows_now_ = counts[0];
    long long kinds = static_cast<long long>(repeated_.kinds());
    MPI_Allreduce(MPI_IN_PLACE, &kinds, 1, MPI_LONG_LONG, MPI_MAX, PETSC_COMM_WORLD);
    row_kinds_ = kinds;
    if (!b.off) return;
    PetscInt ghost_blocks = 0;
    check_(MatGetSize(b.off, nullptr, &ghost_blocks), "MatGetSize");
    ghost_blocks /= dim_;
    std::vector<PetscInt> idx(static_cast<std::size_t>(ghost_blocks * dim_));
    for (PetscInt c = 0; c < ghost_blocks; ++c)
      for (PetscInt e = 0; e < dim_; ++e) idx[static_cast<std::size_t>(c * dim_ + e)] = b.garray[c] * dim_ + e;
    IS from = nullptr;
    check_(ISCreateGeneral(PETSC_COMM_SELF, static_cast<PetscInt>(idx.size()), idx.data(), PETSC_COPY_VALUES, &from), "ISCreateGeneral");
    check_(VecCreateSeq(PETSC_COMM_SELF, static_cast<PetscInt>(idx.size()), &z_ghost_), "VecCreateSeq");
    check_(VecScatterCreate(x_, from, z_ghost_, nullptr, &z_to_ghost_), "VecScatterCreate");
    check_(ISDestroy(&from), "ISDestroy");
  }

  /// The changed nodes' rows of L's owned block against their kinds (a changed row leaves its
  /// kind); the rows still read from a kind, over the ranks (collective).
  void recheck_repeated_rows(const std::vector<std::size_t>& changed) {
    with_block_csr(l_blocks().own, [&](PetscInt, const PetscInt* ia, const PetscInt* ja, const PetscScalar* a) {
      for (std::size_t i : changed) repeated_.recheck(static_cast<int>(i), ia, ja, a);
    });
    long long shared = static_cast<long long>(repeated_.shared_rows());
    MPI_Allreduce(MPI_IN_PLACE, &shared, 1, MPI_LONG_LONG, MPI_SUM, PETSC_COMM_WORLD);
    repeated_rows_now_ = shared;
  }

  /// y (this rank's rows) = L's owned block times z's owned values, from the repeated rows.
  static PetscErrorCode own_block_mult(PetscSolver* self, Mat own, Vec z, Vec y) {
    PetscInt mb = 0;
    const PetscInt *ia = nullptr, *ja = nullptr;
    PetscBool done = PETSC_FALSE;
    PetscCall(MatGetRowIJ(own, 0, PETSC_FALSE, PETSC_TRUE, &mb, &ia, &ja, &done));
    PetscScalar* a = nullptr;
    PetscCall(MatSeqBAIJGetArray(own, &a));
    const PetscScalar* zx = nullptr;
    PetscScalar* yy = nullptr;
    PetscCall(VecGetArrayRead(z, &zx));
    PetscCall(VecGetArray(y, &yy));
    self->repeated_.multiply(ia, ja, a, zx, yy);
    PetscCall(VecRestoreArray(y, &yy));
    PetscCall(VecRestoreArrayRead(z, &zx));
    PetscCall(MatSeqBAIJRestoreArray(own, &a));
    PetscCall(MatRestoreRowIJ(own, 0, PETSC_FALSE, PETSC_TRUE, &mb, &ia, &ja, &done));
    return 0;
  }

  /// y = P (L + H G) P x + D x: P zeroes the prescribed dofs (the system's free rows and columns),
  /// D holds the prescribed dofs' Dirichlet scale (0 on the free ones): the system A, to rounding.
  static PetscErrorCode split_mult(Mat S, Vec x, Vec y) {
    PetscSolver* self = nullptr;
    PetscCall(MatShellGetContext(S, &self));
    PetscCall(PetscLogEventBegin(self->split_event_, S, x, y, 0));
    PetscCall(VecPointwiseMult(self->z_, x, self->free_));
    PetscCall(split_product(self, self->z_, y));
    PetscCall(VecPointwiseMult(y, y, self->free_));
    PetscCall(VecPointwiseMult(self->z_, x, self->dscale_));
    PetscCall(VecAXPY(y, 1.0, self->z_));
    PetscCall(PetscLogEventEnd(self->split_event_, S, x, y, 0));
    return 0;
  }

  /// y = (L + H G) v, the unconstrained rows. L's owned block comes from its repeated rows
  /// (own_block_mult) while its off-rank columns' values travel.
  ///
  /// On several ranks the order hides the ranks' imbalance per product (they are balanced over
  /// L + H + G together, not each): G first, then its ghost dilatations travel while L multiplies,
  /// then H's local parts. The other order, L; G; H, made each of G's and H's products wait for the
  /// rank that was still busy with the one before (on the full Brokenshire model VecScatterEnd per
  /// break event went 0.29 -> 0.24 s, KSPSolve 1.24 -> 1.20 s, docs/benchmarks.md).
  static PetscErrorCode split_product(PetscSolver* self, Vec v, Vec y) {
    PetscCall(MatMult(self->G_, v, self->theta_));
    if (self->theta_to_ghost_) {
      PetscCall(VecScatterBegin(self->theta_to_ghost_, self->theta_, self->theta_ghost_, INSERT_VALUES, SCATTER_FORWARD));
      PetscCall(VecScatterBegin(self->z_to_ghost_, v, self->z_ghost_, INSERT_VALUES, SCATTER_FORWARD));
      Mat Ld = nullptr, Lo = nullptr;
      PetscCall(MatMPIBAIJGetSeqBAIJ(self->L_, &Ld, &Lo, nullptr));
      PetscCall(own_block_mult(self, Ld, v, y));
      PetscCall(VecScatterEnd(self->z_to_ghost_, v, self->z_ghost_, INSERT_VALUES, SCATTER_FORWARD));
      PetscCall(VecGetLocalVector(y, self->y_local_));
      PetscCall(MatMultAdd(Lo, self->z_ghost_, self->y_local_, self->y_local_));
      PetscCall(VecScatterEnd(self->theta_to_ghost_, self->theta_, self->theta_ghost_, INSERT_VALUES, SCATTER_FORWARD));
      Mat Hd = nullptr, Ho = nullptr;
      PetscCall(MatMPIAIJGetSeqAIJ(self->H_, &Hd, &Ho, nullptr));
      PetscCall(VecGetLocalVectorRead(self->theta_, self->theta_local_));
      PetscCall(MatMultAdd(Hd, self->theta_local_, self->y_local_, self->y_local_));
      PetscCall(MatMultAdd(Ho, self->theta_ghost_, self->y_local_, self->y_local_));
      PetscCall(VecRestoreLocalVector(y, self->y_local_));
      PetscCall(VecRestoreLocalVectorRead(self->theta_, self->theta_local_));
    } else {
      PetscCall(own_block_mult(self, self->L_, v, y));
      PetscCall(MatMultAdd(self->H_, self->theta_, y, y));
    }
    return 0;
  }

  static PetscErrorCode split_diagonal(Mat S, Vec d) {
    PetscSolver* self = nullptr;
    PetscCall(MatShellGetContext(S, &self));
    PetscCall(VecCopy(self->diag_, d));
    return 0;
  }

  /// diag_ assembled after set_split_diagonal, and the split operator's state raised: a Jacobi
  /// built on it (the finest smoother's) takes the new diagonal at its next application.
  void finish_split_diagonal() {
    check_(VecAssemblyBegin(diag_), "VecAssemblyBegin");
    check_(VecAssemblyEnd(diag_), "VecAssemblyEnd");
    // (A shell's assembly only raises its state.)
    check_(MatAssemblyBegin(S_, MAT_FINAL_ASSEMBLY), "MatAssemblyBegin");
    check_(MatAssemblyEnd(S_, MAT_FINAL_ASSEMBLY), "MatAssemblyEnd");
  }

  /// P and D of split_mult from the system's constraints and its prescribed rows (s u_i = s v).
  void set_split_masks(const std::vector<double>& value_of_dof) {
    PetscScalar *f = nullptr, *s = nullptr;
    check_(VecGetArray(free_, &f), "VecGetArray");
    check_(VecGetArray(dscale_, &s), "VecGetArray");
    for (std::size_t i = 0; i + 1 < rows_.ptr.size(); ++i) {
      const bool prescribed = !std::isnan(value_of_dof[first_dof_ + i]);
      f[i] = prescribed ? 0.0 : 1.0;
      s[i] = prescribed ? rows_.vals[static_cast<std::size_t>(rows_.ptr[i])] : 0.0;
    }
    check_(VecRestoreArray(dscale_, &s), "VecRestoreArray");
    check_(VecRestoreArray(free_, &f), "VecRestoreArray");
  }

  /// The split rows a break wrote over (sp.changed_nodes) into L_, G_ and H_, whole rows (their
  /// explicit zeros included): the patterns stand.
  void write_split_rows(const SplitRows& sp) {
    const std::size_t d = static_cast<std::size_t>(dim_);
    auto put = [&](Mat X, PetscInt row, const std::vector<int>& ptr, const std::vector<int>& cols, const std::vector<double>& vals, std::size_t i) {
      const auto b = static_cast<std::size_t>(ptr[i]);
      const auto len = static_cast<PetscInt>(ptr[i + 1] - ptr[i]);
      const std::vector<PetscInt> c(cols.begin() + static_cast<std::ptrdiff_t>(b), cols.begin() + static_cast<std::ptrdiff_t>(b) + len);
      check_(MatSetValues(X, 1, &row, len, c.data(), vals.data() + b, INSERT_VALUES), "MatSetValues");
    };
    for (std::size_t i : sp.changed_nodes) {
      for (std::size_t r = 0; r < d; ++r) {
        const auto row = static_cast<PetscInt>(first_dof_ + d * i + r);
        put(L_, row, sp.l_ptr, sp.l_cols, sp.l_vals, d * i + r);
        put(H_, row, sp.h_ptr, sp.h_cols, sp.h_vals, d * i + r);
      }
      put(G_, static_cast<PetscInt>(first_dof_ / d + i), sp.g_ptr, sp.g_cols, sp.g_vals, i);
    }
    for (Mat X : {L_, G_, H_}) {
      check_(MatAssemblyBegin(X, MAT_FINAL_ASSEMBLY), "MatAssemblyBegin");
      check_(MatAssemblyEnd(X, MAT_FINAL_ASSEMBLY), "MatAssemblyEnd");
    }
    recheck_repeated_rows(sp.changed_nodes);
    ++split_updates_;
  }

  /// A kept split operator follows K written in place: its rows too, or it goes (built again at
  /// the solve) when K's split was assembled anew.
  void follow_split(const OwnedRows& K) {
    if (!S_) return;
    if (K.split.present && K.split.kept_pattern) {
      write_split_rows(K.split);
      finish_split_diagonal();
    } else {
      release_split();
    }
  }

  void release_split() {
    for (Mat* X : {&S_, &L_, &G_, &H_}) if (*X) MatDestroy(X);
    for (Vec* v : {&z_, &theta_, &free_, &dscale_, &theta_ghost_, &theta_local_, &y_local_, &diag_, &z_ghost_, &f_}) if (*v) VecDestroy(v);
    if (theta_to_ghost_) VecScatterDestroy(&theta_to_ghost_);
    if (z_to_ghost_) VecScatterDestroy(&z_to_ghost_);
  }

  /// The iterations' operator: the split one, else the block copy, else A.
  Mat current_operator() const { return S_ ? S_ : B_ ? B_ : A_; }

  /// The constraints are those of the last system (the same dofs prescribed to the same values).
  bool same_constraints(const std::vector<double>& value_of_dof) const {
    return value_of_dof.size() == constraints_.size() &&
           std::memcmp(value_of_dof.data(), constraints_.data(), value_of_dof.size() * sizeof(double)) == 0;
  }

  /// A (the system with its Dirichlet rows), b and the warm start x from the owned rows.
  void build_system(const OwnedRows& K, const std::vector<double>& value_of_dof, const std::vector<double>& coords,
                    const std::vector<double>& u) {
    a_built_ = false;
    const std::size_t n = K.rows(), N = value_of_dof.size();
    const bool same_layout = first_dof_ == K.first_dof && rows_.ptr.size() == n + 1;
    first_dof_ = K.first_dof;
    // Kept factors need their own A (the Woodbury base); any other A takes a change in place.
    const bool in_place = A_ && same_layout && !factorization_ && !upd_;
    // K written over in place with the same constraints (a break): only its changed rows are
    // built, and the other rows of A and b stand.
    int rows_only = in_place && K.kept_pattern && same_constraints(value_of_dof) ? 1 : 0;
    SystemRows part;
    std::vector<PetscScalar> part_rhs;
    if (rows_only) {
      for (std::size_t i : K.changed) {
        part_rhs.push_back(system_row(K, i, value_of_dof, part.cols, part.vals));
        part.ptr.push_back(static_cast<PetscInt>(part.cols.size()));
        const std::size_t k = part.ptr.size() - 2;
        if (!within_pattern(part.cols.data() + part.ptr[k], part.cols.data() + part.ptr[k + 1], rows_.cols.data() + rows_.ptr[i],
                            rows_.cols.data() + rows_.ptr[i + 1])) {
          rows_only = 0;
          break;
        }
      }
    }
    MPI_Allreduce(MPI_IN_PLACE, &rows_only, 1, MPI_INT, MPI_LAND, PETSC_COMM_WORLD);  // the matrix is collective
    if (rows_only) {
      for (std::size_t k = 0; k < K.changed.size(); ++k) {
        const std::size_t i = K.changed[k];
        write_row(i, part.cols.data() + part.ptr[k], part.vals.data() + part.ptr[k], part.ptr[k + 1] - part.ptr[k]);
        rhs_[i] = part_rhs[k];
      }
      assemble_updates();
      follow_split(K);
      ++updates_in_place_;
      ++updates_of_changed_rows_;
      write_vectors(rhs_, value_of_dof, u, n, N);
      return;
    }
    SystemRows next;
    std::vector<PetscInt>& ptr = next.ptr;
    std::vector<PetscInt>& cols = next.cols;
    std::vector<PetscScalar>& vals = next.vals;
    ptr.assign(n + 1, 0);
    rhs_.assign(n, 0.0);
    constraints_ = value_of_dof;
    cols.reserve(K.cols.size());
    vals.reserve(K.vals.size());
    for (std::size_t i = 0; i < n; ++i) {
      rhs_[i] = system_row(K, i, value_of_dof, cols, vals);
      ptr[i + 1] = static_cast<PetscInt>(cols.size());
    }
    // A change of K (a break) whose rows keep within the pattern of A: only the rows whose values
    // differ are written into A, with explicit zeros where a term vanished (a broken bond's block).
    // The kept preconditioner then smooths with this K, and A is neither rebuilt (its CSR
    // preallocation is the costly part of a re-solve) nor held twice. A new column (a node switched
    // to PD reaches further) builds A anew.
    int keep = in_place ? 1 : 0;
    for (std::size_t i = 0; keep && i < n; ++i)
      keep = within_pattern(cols.data() + ptr[i], cols.data() + ptr[i + 1], rows_.cols.data() + rows_.ptr[i],
                            rows_.cols.data() + rows_.ptr[i + 1]);
    MPI_Allreduce(MPI_IN_PLACE, &keep, 1, MPI_INT, MPI_LAND, PETSC_COMM_WORLD);  // the matrix is collective: all ranks or none
    if (keep) {
      for (std::size_t i = 0; i < n; ++i) write_row(i, cols.data() + ptr[i], vals.data() + ptr[i], ptr[i + 1] - ptr[i]);
      assemble_updates();
      follow_split(K);
      ++updates_in_place_;
      write_vectors(rhs_, value_of_dof, u, n, N);
      return;
    }
    rows_ = std::move(next);
    a_built_ = true;
    stale_rows_.clear();
    stale_.assign(n, 0);
    if (A_) check_(MatDestroy(&A_), "MatDestroy");
    if (B_) check_(MatDestroy(&B_), "MatDestroy");  // copied again once the new A is kept
    release_split();
    check_(MatCreate(PETSC_COMM_WORLD, &A_), "MatCreate");
    check_(MatSetSizes(A_, static_cast<PetscInt>(n), static_cast<PetscInt>(n), static_cast<PetscInt>(N), static_cast<PetscInt>(N)), "MatSetSizes");
    check_(MatSetBlockSize(A_, dim_), "MatSetBlockSize");
    check_(MatSetType(A_, MATAIJ), "MatSetType");
    // Exact preallocation: the CSR of the owned rows is the pattern (and the values).
    check_(MatSeqAIJSetPreallocationCSR(A_, rows_.ptr.data(), rows_.cols.data(), rows_.vals.data()), "MatSeqAIJSetPreallocationCSR");
    check_(MatMPIAIJSetPreallocationCSR(A_, rows_.ptr.data(), rows_.cols.data(), rows_.vals.data()), "MatMPIAIJSetPreallocationCSR");
    // Later updates write into this pattern only, and every rank sets its own rows.
    check_(MatSetOption(A_, MAT_NEW_NONZERO_LOCATION_ERR, PETSC_TRUE), "MatSetOption");
    check_(MatSetOption(A_, MAT_NO_OFF_PROC_ENTRIES, PETSC_TRUE), "MatSetOption");
    // The near-null space of elasticity (rigid-body modes) from the owned nodes' coordinates.
    Vec xyz = nullptr;
    check_(VecCreateMPI(PETSC_COMM_WORLD, static_cast<PetscInt>(n), static_cast<PetscInt>(N), &xyz), "VecCreateMPI");
    check_(VecSetBlockSize(xyz, dim_), "VecSetBlockSize");
    PetscScalar* a = nullptr;
    check_(VecGetArray(xyz, &a), "VecGetArray");
    std::copy(coords.begin(), coords.end(), a);
    check_(VecRestoreArray(xyz, &a), "VecRestoreArray");
    MatNullSpace nsp = nullptr;
    check_(MatNullSpaceCreateRigidBody(xyz, &nsp), "MatNullSpaceCreateRigidBody");
    check_(MatSetNearNullSpace(A_, nsp), "MatSetNearNullSpace");
    check_(MatNullSpaceDestroy(&nsp), "MatNullSpaceDestroy");
    check_(VecDestroy(&xyz), "VecDestroy");
    if (!x_) {
      check_(MatCreateVecs(A_, &x_, &b_), "MatCreateVecs");
      check_(VecDuplicate(x_, &r_), "VecDuplicate");
      check_(VecDuplicate(x_, &warm_), "VecDuplicate");
    }
    write_vectors(rhs_, value_of_dof, u, n, N);
  }

  /// Whether the sorted columns [c, ce) are all among the sorted columns [k, ke).
  static bool within_pattern(const PetscInt* c, const PetscInt* ce, const PetscInt* k, const PetscInt* ke) {
    for (; c != ce; ++c) {
      while (k != ke && *k < *c) ++k;
      if (k == ke || *k != *c) return false;
    }
    return true;
  }

  /// b = rhs and the warm start x (the prescribed values, else the last u) on the owned rows.
  void write_vectors(const std::vector<PetscScalar>& rhs, const std::vector<double>& value_of_dof, const std::vector<double>& u,
                     std::size_t n, std::size_t N) {
    PetscScalar* a = nullptr;
    check_(VecGetArray(b_, &a), "VecGetArray");
    std::copy(rhs.begin(), rhs.end(), a);
    check_(VecRestoreArray(b_, &a), "VecRestoreArray");
    check_(VecGetArray(x_, &a), "VecGetArray");
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t g = first_dof_ + i;
      a[i] = !std::isnan(value_of_dof[g]) ? value_of_dof[g] : (u.size() == N ? u[g] : 0.0);
    }
    check_(VecRestoreArray(x_, &a), "VecRestoreArray");
    check_(VecCopy(x_, warm_), "VecCopy");
  }

  /// The KSP with the defaults, then solver.petsc_options.
  void configure() {
    configuring_failed_ = true;
    check_(KSPCreate(PETSC_COMM_WORLD, &ksp_), "KSPCreate");
    check_(KSPSetType(ksp_, KSPGMRES), "KSPSetType");
    check_(KSPGMRESSetRestart(ksp_, 100), "KSPGMRESSetRestart");
    // Right preconditioning: GMRES then minimizes the true residual, the one the tolerance judges
    // (left-preconditioned GMRES stopped at a true residual of 2.7e-7 on a Hex8 matrix of this size).
    check_(KSPSetPCSide(ksp_, PC_RIGHT), "KSPSetPCSide");
    check_(KSPSetNormType(ksp_, KSP_NORM_UNPRECONDITIONED), "KSPSetNormType");
    check_(KSPSetTolerances(ksp_, P_.tolerance, 1e-300, PETSC_DEFAULT, P_.max_iterations), "KSPSetTolerances");
    check_(KSPSetInitialGuessNonzero(ksp_, PETSC_TRUE), "KSPSetInitialGuessNonzero");
    PC pc = nullptr;
    check_(KSPGetPC(ksp_, &pc), "KSPGetPC");
    check_(PCSetType(pc, PCGAMG), "PCSetType");
    check_(PCGAMGSetType(pc, PCGAMGAGG), "PCGAMGSetType");
    check_(PCGAMGSetNSmooths(pc, 1), "PCGAMGSetNSmooths");
    if (!P_.petsc_options.empty()) check_(PetscOptionsInsertString(nullptr, P_.petsc_options.c_str()), "solver.petsc_options");
    check_(KSPMonitorSet(ksp_, monitor, this, nullptr), "KSPMonitorSet");
    check_(KSPSetFromOptions(ksp_), "KSPSetFromOptions");
    // A direct solve (preonly) takes no initial guess; every Krylov method starts from the last u.
    PetscBool preonly = PETSC_FALSE;
    check_(PetscObjectTypeCompare(reinterpret_cast<PetscObject>(ksp_), KSPPREONLY, &preonly), "PetscObjectTypeCompare");
    if (preonly) check_(KSPSetInitialGuessNonzero(ksp_, PETSC_FALSE), "KSPSetInitialGuessNonzero");
    configuring_failed_ = false;
  }

  static PetscErrorCode monitor(KSP, PetscInt it, PetscReal rnorm, void* ctx) {
    auto* self = static_cast<PetscSolver*>(ctx);
    if (self->progress_.cancel_requested()) return PETSC_ERR_USER;
    if (it > 0 && it % 20 == 0)
      self->progress_.report(self->fraction_, "PETSc " + self->ksp_description() + ": " + std::to_string(it) + " iterations, residual norm " +
                                                  format_number(static_cast<double>(rnorm)));
    return 0;
  }

  Attempt run_ksp(SolveCounters& c, bool first) {
    Attempt at;
    PetscBool reuse = PETSC_FALSE;
    check_(KSPGetReusePreconditioner(ksp_, &reuse), "KSPGetReusePreconditioner");
    auto t = Clock::now();
    check_(KSPSetUp(ksp_), "KSPSetUp");
    PC pc = nullptr;
    check_(KSPGetPC(ksp_, &pc), "KSPGetPC");
    check_(PCSetUp(pc), "PCSetUp");  // the preconditioner's setup, timed apart from the iterations
    finest_level_on_current_operator(pc);
    // A coupled operator's hierarchy serves the break events' re-solves: its finest restriction
    // is worth a matrix of its own.
    if (!reuse && pc_has_pd_rows_) explicit_restriction(pc);
    const double setup = seconds_since(t);
    if (!reuse) {
      ++setups_;
      setup_s_ += setup;
      c.analyse_s += setup;
      ++c.factorizations;
    }
    if (first) {
      KSPType kt = nullptr;
      PCType pt = nullptr;
      check_(KSPGetType(ksp_, &kt), "KSPGetType");
      check_(PCGetType(pc, &pt), "PCGetType");
      ksp_type_ = kt ? kt : "";
      pc_type_ = pt ? pt : "";
      factorization_ = ksp_type_ == KSPPREONLY && pc_type_ == PCLU;
    }
    first_setup_pending_ = false;
    if (first) check_unused_options();
    t = Clock::now();
    check_(KSPSolve(ksp_, b_, x_), "KSPSolve");
    const double solve = seconds_since(t);
    // Which matrix the iterations multiplied with, as PETSc holds them: the outer operator, and a
    // multigrid's finest smoother.
    Mat outer = nullptr;
    check_(KSPGetOperators(ksp_, &outer, nullptr), "KSPGetOperators");
    if (outer != A_) {
      ++(outer == S_ ? split_operator_solves_ : block_operator_solves_);
      if (KSP smoother = finest_smoother(pc)) {
        Mat amat = nullptr;
        check_(KSPGetOperators(smoother, &amat, nullptr), "KSPGetOperators");
        if (amat == outer) ++finest_level_on_outer_solves_;
      }
    }
    solve_s_ += solve;
    c.solve_s += solve;
    PetscInt its = 0;
    check_(KSPGetIterationNumber(ksp_, &its), "KSPGetIterationNumber");
    check_(KSPGetConvergedReason(ksp_, &at.reason), "KSPGetConvergedReason");
    at.iterations = static_cast<int>(its);
    c.iterations += its;
    // The true relative residual ||b - A x|| / ||b||, whatever norm the KSP watched (the split
    // operator is A to rounding, and A may hold older rows while it runs the iterations).
    check_(MatMult(S_ ? S_ : A_, x_, r_), "MatMult");
    check_(VecAYPX(r_, -1.0, b_), "VecAYPX");
    PetscReal rn = 0, bn = 0;
    check_(VecNorm(r_, NORM_2, &rn), "VecNorm");
    check_(VecNorm(b_, NORM_2, &bn), "VecNorm");
    at.residual = bn > 0 ? static_cast<double>(rn / bn) : static_cast<double>(rn);
    return at;
  }

  /// Options of solver.petsc_options that nothing read are typing errors: refuse them.
  void check_unused_options() {
    std::string unused;
    for (const auto& name : user_options_) {
      PetscBool used = PETSC_FALSE;
      check_(PetscOptionsUsed(nullptr, name.c_str() + 1, &used), "PetscOptionsUsed");  // the database names have no '-'

      if (!used) unused += (unused.empty() ? "" : ", ") + name;
    }
    if (!unused.empty()) {
      first_setup_pending_ = true;  // reported as the options' fault
      throw PetscFailure("PETSc does not use " + unused + " with this solver (" + ksp_description() + ")");
    }
  }

  /// After a factorization of this K: it becomes the base of the row updates that follow.
  void start_woodbury(std::size_t total) {
    upd_.reset();
    base_.reset();
    woodbury_rank_cap_ = static_cast<int>(std::min<double>(P_.update_rank, std::floor(kWoodburyBytes / (8.0 * static_cast<double>(total)))));
    if (woodbury_rank_cap_ < 1) return;  // W would not fit: every change refactorizes
    PC pc = nullptr;
    check_(KSPGetPC(ksp_, &pc), "KSPGetPC");
    base_ = std::make_unique<PetscFactoredBase>(pc, A_, first_dof_, rows_.ptr.size() - 1, total);
    if (!base_->usable()) {
      base_.reset();
      return;
    }
    base_rows_ = rows_;
    upd_ = std::make_unique<WoodburyRowUpdate>(*base_, static_cast<std::size_t>(woodbury_rank_cap_));
  }

  /// Row i of the current system minus the base's (exact differences; an unchanged row gives none).
  void row_delta(std::size_t i, SparseRow& d) const {
    d.cols.clear();
    d.vals.clear();
    auto a = static_cast<std::size_t>(base_rows_.ptr[i]);
    const auto ae = static_cast<std::size_t>(base_rows_.ptr[i + 1]);
    auto b = static_cast<std::size_t>(rows_.ptr[i]);
    const auto be = static_cast<std::size_t>(rows_.ptr[i + 1]);
    while (a < ae || b < be) {
      PetscInt col;
      double v;
      if (b >= be || (a < ae && base_rows_.cols[a] < rows_.cols[b])) {
        col = base_rows_.cols[a];
        v = -base_rows_.vals[a++];
      } else if (a >= ae || rows_.cols[b] < base_rows_.cols[a]) {
        col = rows_.cols[b];
        v = rows_.vals[b++];
      } else {
        col = rows_.cols[b];
        v = rows_.vals[b++] - base_rows_.vals[a++];
      }
      if (v != 0.0) {
        d.cols.push_back(static_cast<int>(col));
        d.vals.push_back(v);
      }
    }
  }

  template <class T>
  std::vector<T> all_gather_v(const std::vector<T>& mine, MPI_Datatype type) {
    int count = static_cast<int>(mine.size());
    std::vector<int> counts(static_cast<std::size_t>(size_)), offsets(static_cast<std::size_t>(size_) + 1, 0);
    MPI_Allgather(&count, 1, MPI_INT, counts.data(), 1, MPI_INT, PETSC_COMM_WORLD);
    for (int r = 0; r < size_; ++r) offsets[static_cast<std::size_t>(r) + 1] = offsets[static_cast<std::size_t>(r)] + counts[static_cast<std::size_t>(r)];
    std::vector<T> all(static_cast<std::size_t>(offsets.back()));
    MPI_Allgatherv(mine.data(), count, type, all.data(), counts.data(), offsets.data(), type, PETSC_COMM_WORLD);
    return all;
  }

  /// The Woodbury row update of the kept factors for the current system (replicated on every rank:
  /// each rank contributes its changed rows, all ranks hold all of them); nullopt when the changed
  /// rows pass what the update takes or the solve misses the tolerance (the caller factorizes).
  std::optional<std::vector<double>> woodbury_solve(std::size_t total, SolveCounters& c, LastSolve& last) {
    const auto t = Clock::now();
    // This rank's changed rows: (row, count) pairs, their columns and values.
    std::vector<PetscInt> head, cols;
    std::vector<double> vals;
    SparseRow d;
    for (std::size_t i = 0; i + 1 < rows_.ptr.size(); ++i) {
      const auto g = static_cast<int>(first_dof_ + i);
      row_delta(i, d);
      if (d.cols.empty() && !upd_->has_row(g)) continue;
      head.push_back(g);
      head.push_back(static_cast<PetscInt>(d.cols.size()));
      cols.insert(cols.end(), d.cols.begin(), d.cols.end());
      vals.insert(vals.end(), d.vals.begin(), d.vals.end());
    }
    const auto all_head = all_gather_v(head, MPIU_INT);
    const auto all_cols = all_gather_v(cols, MPIU_INT);
    const auto all_vals = all_gather_v(vals, MPI_DOUBLE);
    const std::size_t budget = P_.update_new_rows > 0 ? static_cast<std::size_t>(P_.update_new_rows) : upd_->max_rank() / 2 + 1;
    std::size_t added = 0, at = 0;
    for (std::size_t h = 0; h + 1 < all_head.size(); h += 2) {
      const int g = static_cast<int>(all_head[h]);
      const auto m = static_cast<std::size_t>(all_head[h + 1]);
      SparseRow delta;
      delta.cols.assign(all_cols.begin() + static_cast<long>(at), all_cols.begin() + static_cast<long>(at + m));
      delta.vals.assign(all_vals.begin() + static_cast<long>(at), all_vals.begin() + static_cast<long>(at + m));
      at += m;
      if (!delta.cols.empty() && !upd_->has_row(g) && ++added > budget) return std::nullopt;
      if (!upd_->set_row(g, std::move(delta))) return std::nullopt;
    }
    const std::vector<double> b = gather(b_, total);
    const long long columns_before = upd_->stats().columns;
    auto x = upd_->solve(b, P_.tolerance);
    c.woodbury_columns += upd_->stats().columns - columns_before;
    if (!x) return std::nullopt;
    // The true residual of the distributed system, as for every other solve.
    PetscScalar* a = nullptr;
    check_(VecGetArray(x_, &a), "VecGetArray");
    for (std::size_t i = 0; i + 1 < rows_.ptr.size(); ++i) a[i] = (*x)[first_dof_ + i];
    check_(VecRestoreArray(x_, &a), "VecRestoreArray");
    check_(MatMult(A_, x_, r_), "MatMult");
    check_(VecAYPX(r_, -1.0, b_), "VecAYPX");
    PetscReal rn = 0, bn = 0;
    check_(VecNorm(r_, NORM_2, &rn), "VecNorm");
    check_(VecNorm(b_, NORM_2, &bn), "VecNorm");
    const double residual = bn > 0 ? static_cast<double>(rn / bn) : static_cast<double>(rn);
    if (!(residual <= P_.tolerance)) return std::nullopt;
    const double s = seconds_since(t);
    ++woodbury_solves_;
    ++c.woodbury_solves;
    c.woodbury_s += s;
    c.woodbury_max_rank = std::max(c.woodbury_max_rank, static_cast<int>(upd_->rank()));
    c.min_capacitance_rcond = std::min(c.min_capacitance_rcond, upd_->stats().capacitance_rcond);
    c.worst_residual = std::max(c.worst_residual, residual);
    worst_residual_ = std::max(worst_residual_, residual);
    last.residual = residual;
    last.iterations = 0;
    return std::move(*x);
  }

  std::vector<double> gather(Vec v, std::size_t total) {
    if (!to_all_) check_(VecScatterCreateToAll(v, &to_all_, &all_), "VecScatterCreateToAll");
    check_(VecScatterBegin(to_all_, v, all_, INSERT_VALUES, SCATTER_FORWARD), "VecScatterBegin");
    check_(VecScatterEnd(to_all_, v, all_, INSERT_VALUES, SCATTER_FORWARD), "VecScatterEnd");
    const PetscScalar* a = nullptr;
    check_(VecGetArrayRead(all_, &a), "VecGetArrayRead");
    std::vector<double> out(a, a + total);
    check_(VecRestoreArrayRead(all_, &a), "VecRestoreArrayRead");
    return out;
  }
};

}  // namespace

MpiWorld init_petsc() {
  PetscBool up = PETSC_FALSE;
  PetscInitialized(&up);
  if (!up) {
    // ccmpd keeps its own signal handling; PETSc's options come from the spec only.
    PetscOptionsSetValue(nullptr, "-no_signal_handler", nullptr);
    if (PetscInitializeNoArguments() != 0) throw std::runtime_error("PetscInitialize failed");
    started_here = true;
  }
  MpiWorld w;
  MPI_Comm_rank(PETSC_COMM_WORLD, &w.rank);
  MPI_Comm_size(PETSC_COMM_WORLD, &w.size);
  return w;
}

void finalize_petsc() {
  PetscBool up = PETSC_FALSE;
  PetscInitialized(&up);
  if (up && started_here) PetscFinalize();
  started_here = false;
}

std::unique_ptr<SystemSolver> make_system_solver(const SolverParams& p, int dim, Progress& progress) {
  return std::make_unique<PetscSolver>(p, dim, progress);
}

}  // namespace ccmpd::fracture
