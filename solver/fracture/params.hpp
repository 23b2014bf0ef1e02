#pragma once
// The parameters of the sequentially linear crack driver (spec sections `loading`, `fracture`,
// `solver`, `snapshots`), shared by the 2D and 3D crack scenes; each scene gives its defaults.
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "core/error.hpp"

namespace ccmpd::fracture {

/// How a K that changed (broken bonds, switched nodes) is solved with a direct backend
/// (fracture.update): Woodbury row updates of the last LU, GMRES preconditioned by the last LU,
/// or a fresh factorization.
enum class UpdateMode { woodbury, gmres, refactorize };
const char* update_mode_name(UpdateMode m);

/// solver.type: UMFPACK LU ("direct"), preconditioned BiCGSTAB ("iterative", also "bicgstab"), or
/// PETSc KSP on the whole system with its rows distributed over the MPI ranks ("petsc").
enum class SolverType { direct, iterative, petsc };
/// petsc: the prescribed dofs stay in the system as rows s u_i = s v_i, with s the row's own
/// diagonal K_ii ("diagonal", the stiffness' magnitude) or 1 ("one").
enum class DirichletScale { diagonal, one };
enum class Preconditioner { jacobi, ilut };

/// Whether a PETSc options string makes the KSP a factorization (-ksp_type preonly -pc_type lu, the
/// last value of each counting): its factors then take Woodbury row updates after a change of K.
bool petsc_options_factorize(const std::string& options);

struct SolverParams {
  SolverType type = SolverType::direct;
  Preconditioner preconditioner = Preconditioner::jacobi;
  double tolerance = 1e-10;          // iterative, petsc: true relative residual ||b - K u|| / ||b||
  int max_iterations = 5000;         // iterative, petsc
  std::string petsc_options;         // petsc: a PETSc options string (solver.petsc_options)
  DirichletScale dirichlet_scale = DirichletScale::diagonal;  // petsc
  double rebuild_factor = 3.0;       // petsc: rebuild the reused preconditioner past this * the cold iterations
  bool block_operator = true;        // petsc: the Krylov products and the fine smoother on a BAIJ copy of A
  bool split_dilatation = true;      // petsc, with block_operator: a state-based 3D operator applied as L + H G
  UpdateMode update = UpdateMode::woodbury;  // petsc: woodbury when the options factorize, else refactorize
  int update_rank = 600;             // woodbury: most rows changed since the last factorization
  int update_new_rows = 0;           // woodbury: most rows one change may add (0: update_rank / 2)
  int update_iterations = 8;         // gmres: at most this many iterations, else refactorize
  double lu_residual_tol = 1e-10;    // direct: refine the LU solve while above this
  bool metis = false;                // direct: METIS ordering
};

/// switching.scheme: how the run's own typing grows beyond the PD seed. Every scheme switches the
/// FEM nodes within delta of broken bonds (scheme 1 of section 5.1: a broken bond must lie in PD);
/// "e_r" then adds nodes where the out-of-balance (89)/(91) comes from until e_r <= e_r_target,
/// "d2" grows the PD region into the FEM nodes next to it whose D^2(u) (90) exceeds d2_threshold
/// (section 6's adaptivity; the laws in adaptive_switching.hpp).
enum class SwitchingScheme { scheme1, e_r, d2 };
const char* switching_scheme_name(SwitchingScheme s);

struct SwitchingParams {
  SwitchingScheme scheme = SwitchingScheme::scheme1;
  double e_r_target = 0.0;           // "e_r": grow while e_r of the run's typing is above this
  long long max_pd_nodes = 0;        // "e_r", "d2": adaptive growth stops at this many PD nodes (0: no budget)
  double d2_threshold = 0.0;         // "d2": FEM nodes next to PD with D^2(lambda u1) above this become PD
  int centres = 1;                   // "e_r": nodes of largest spurious reaction grown per re-solve
  bool post_scheme1 = true;          // "e_r", "d2": also post-process each step with the scheme 1 typing
  bool adaptive() const { return scheme != SwitchingScheme::scheme1; }
};

/// The scene's defaults where the spec is silent.
struct Defaults {
  double final_displacement = 0.0;
  int steps = 1;
  double seed_radius = 0.0;
  UpdateMode update = UpdateMode::woodbury;
  int update_iterations = 8;
  int snapshot_count = 10;           // snapshots every steps / snapshot_count steps
  double lu_residual_tol = 1e-10;
  bool metis = false;
};

struct Params {
  double final_displacement = 0.0;   // |u| at the loaded dof at the last step
  int steps = 1;
  double G0 = 0.0;
  double s0 = 0.0;                   // critical stretch (fracture.s0 or from G0)
  double break_tolerance = 1e-9;     // break every bond with s >= (1 - tol) s_max at once
  int max_events = 100000;           // bond-breaking re-solves in the whole run
  double seed_radius = 0.0;          // PD seed around the pre-crack or notch tip
  double seed_fraction = 0.5;        // seed when the FEM field stretches a tip bond to this * s0
  bool scheme2 = true;               // post-process with the scheme 2 typing (2 delta)
  SolverParams solver;
  SwitchingParams switching;         // spec section `switching`
  std::vector<int> snapshot_steps;   // steps whose node fields go to the run file
};

/// Fills the driver's part of `p` from the spec document `d`; `s0_of_G0` is the model's critical
/// stretch for the material's G0 (used when fracture.s0 is absent).
void read_params(const nlohmann::json& d, const Defaults& defaults, double s0_of_G0, Params& p);

/// The refusals common to both crack scenes: G0 or s0 present, a positive s0, at least one step,
/// a fracture.update that the solver type has, and the keys a switching scheme needs (a positive
/// switching.e_r_target with "e_r", a positive switching.d2_threshold with "d2").
std::vector<Error> check_params(const nlohmann::json& d, const Params& p, const char* scene);

/// The `fracture` block of the result's scene_parameters.
nlohmann::json describe(const Params& p);

/// The `switching` block of the result's scene_parameters.
nlohmann::json describe_switching(const SwitchingParams& s);

}  // namespace ccmpd::fracture
