// solver.type "petsc": the whole system K u = f as a PETSc AIJ matrix (block size = dim, exact
// preallocation from the owned rows), solved by a KSP that is kept across the driver's re-solves.
// Default: GMRES(100), right-preconditioned (so that its residual is the true one), with GAMG
// smoothed aggregation and the rigid-body near-null space of the node coordinates; solver.
// petsc_options overrides any of it. After a change of K the preconditioner of the last cold solve
// is reused (warm start from the last u) and rebuilt only when a solve needs more than
// rebuild_factor times the cold iterations, fails, or misses the tolerance.
#include <petscksp.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "core/elapsed.hpp"
#include "fracture/system_solver.hpp"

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
  }

  ~PetscSolver() override {
    release_layout();
    if (A_) MatDestroy(&A_);
    // The options database is the process's: take this spec's options out again.
    for (const auto& name : user_options_) PetscOptionsClearValue(nullptr, name.c_str());
  }

  std::pair<std::size_t, std::size_t> owned_nodes(std::size_t nodes) const override {
    const auto r = static_cast<std::size_t>(rank_), s = static_cast<std::size_t>(size_);
    if (bounds_.size() == s + 1 && bounds_.back() == nodes) return {bounds_[r], bounds_[r + 1]};
    return {nodes * r / s, nodes * (r + 1) / s};
  }

  void split_nodes(std::vector<std::size_t> bounds) override {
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
      check_(KSPSetOperators(ksp_, A_, A_), "KSPSetOperators");
      bool reused = !configuring;
      check_(KSPSetReusePreconditioner(ksp_, reused ? PETSC_TRUE : PETSC_FALSE), "KSPSetReusePreconditioner");
      auto attempt = run_ksp(c, configuring);
      configuring = false;
      const bool poor = attempt.reason < 0 || !(attempt.residual <= P_.tolerance) ||
                        (cold_iterations_ >= 0 && attempt.iterations > P_.rebuild_factor * std::max(cold_iterations_, 1));
      if (reused && poor) {
        // The old hierarchy no longer fits this K: build a new one and solve again from the warm start.
        ++rebuilds_;
        check_(VecCopy(warm_, x_), "VecCopy");
        check_(KSPSetReusePreconditioner(ksp_, PETSC_FALSE), "KSPSetReusePreconditioner");
        attempt = run_ksp(c, false);
        reused = false;
      }
      if (!reused) cold_iterations_ = attempt.iterations;
      last.residual = attempt.residual;
      last.iterations = attempt.iterations;
      worst_residual_ = std::max(worst_residual_, attempt.residual);
      c.worst_residual = std::max(c.worst_residual, attempt.residual);
      if (attempt.reason < 0 || !(attempt.residual <= P_.tolerance))
        return std::vector<Error>{{"/solver", "PETSc " + ksp_description() + " did not reach the tolerance " + format_number(P_.tolerance) +
                                                  ": " + KSPConvergedReasons[attempt.reason] + " after " + std::to_string(attempt.iterations) +
                                                  " iterations, true relative residual " + format_number(attempt.residual) +
                                                  " (raise solver.max_iterations or choose another solver.petsc_options)",
                                   ErrorKind::numerical}};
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
           "; changes of K: the last preconditioner reused, rebuilt past " + format_number(P_.rebuild_factor) + "x the cold iterations";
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
  Vec x_ = nullptr, b_ = nullptr, r_ = nullptr, warm_ = nullptr, all_ = nullptr;
  VecScatter to_all_ = nullptr;
  std::string ksp_type_, pc_type_;
  int cold_iterations_ = -1, setups_ = 0, rebuilds_ = 0, splits_ = 0;
  std::vector<std::size_t> bounds_;  // split_nodes: rank r owns nodes [bounds_[r], bounds_[r+1])
  double worst_residual_ = 0.0, setup_s_ = 0.0, solve_s_ = 0.0, fraction_ = 0.0;
  bool configuring_failed_ = false, first_setup_pending_ = true;

  /// Frees what is sized by the row layout: the KSP (and its preconditioner), the vectors and the
  /// gather scatter (the matrix is built anew at every solve).
  void release_layout() {
    if (ksp_) KSPDestroy(&ksp_);
    for (Vec* v : {&x_, &b_, &r_, &warm_, &all_}) if (*v) VecDestroy(v);
    if (to_all_) VecScatterDestroy(&to_all_);
  }

  std::string ksp_description() const { return ksp_type_.empty() ? std::string("KSP") : ksp_type_ + " + " + pc_type_; }

  /// A (the system with its Dirichlet rows), b and the warm start x from the owned rows.
  void build_system(const OwnedRows& K, const std::vector<double>& value_of_dof, const std::vector<double>& coords,
                    const std::vector<double>& u) {
    const std::size_t n = K.rows(), N = value_of_dof.size();
    std::vector<PetscInt> ptr(n + 1, 0), cols;
    std::vector<PetscScalar> vals, rhs(n, 0.0);
    cols.reserve(K.cols.size());
    vals.reserve(K.vals.size());
    for (std::size_t i = 0; i < n; ++i) {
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
        rhs[i] = s * v;
      } else {
        // The prescribed columns move to the right-hand side (as MatZeroRowsColumns would).
        for (int t = K.ptr[i]; t < K.ptr[i + 1]; ++t) {
          const auto j = static_cast<std::size_t>(K.cols[static_cast<std::size_t>(t)]);
          const double kv = K.vals[static_cast<std::size_t>(t)];
          if (std::isnan(value_of_dof[j])) {
            cols.push_back(static_cast<PetscInt>(j));
            vals.push_back(kv);
          } else {
            rhs[i] -= kv * value_of_dof[j];
          }
        }
      }
      ptr[i + 1] = static_cast<PetscInt>(cols.size());
    }
    if (A_) check_(MatDestroy(&A_), "MatDestroy");
    check_(MatCreate(PETSC_COMM_WORLD, &A_), "MatCreate");
    check_(MatSetSizes(A_, static_cast<PetscInt>(n), static_cast<PetscInt>(n), static_cast<PetscInt>(N), static_cast<PetscInt>(N)), "MatSetSizes");
    check_(MatSetBlockSize(A_, dim_), "MatSetBlockSize");
    check_(MatSetType(A_, MATAIJ), "MatSetType");
    // Exact preallocation: the CSR of the owned rows is the pattern (and the values).
    check_(MatSeqAIJSetPreallocationCSR(A_, ptr.data(), cols.data(), vals.data()), "MatSeqAIJSetPreallocationCSR");
    check_(MatMPIAIJSetPreallocationCSR(A_, ptr.data(), cols.data(), vals.data()), "MatMPIAIJSetPreallocationCSR");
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
    check_(VecGetArray(b_, &a), "VecGetArray");
    std::copy(rhs.begin(), rhs.end(), a);
    check_(VecRestoreArray(b_, &a), "VecRestoreArray");
    check_(VecGetArray(x_, &a), "VecGetArray");
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t g = K.first_dof + i;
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
    }
    first_setup_pending_ = false;
    if (first) check_unused_options();
    t = Clock::now();
    check_(KSPSolve(ksp_, b_, x_), "KSPSolve");
    const double solve = seconds_since(t);
    solve_s_ += solve;
    c.solve_s += solve;
    PetscInt its = 0;
    check_(KSPGetIterationNumber(ksp_, &its), "KSPGetIterationNumber");
    check_(KSPGetConvergedReason(ksp_, &at.reason), "KSPGetConvergedReason");
    at.iterations = static_cast<int>(its);
    c.iterations += its;
    // The true relative residual ||b - A x|| / ||b||, whatever norm the KSP watched.
    check_(MatMult(A_, x_, r_), "MatMult");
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
