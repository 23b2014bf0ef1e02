#pragma once
// Scene three_point_bending (Ongaro et al. 2021, section 5.1): a plate with a pre-crack, pinned at
// A, on a roller at B, a downward displacement imposed at C in steps; the crack grows by breaking
// state-based PD bonds (sequentially linear, Ni et al. 2019), FEM nodes switch to PD around broken
// bonds (scheme 1), and every step is also post-processed with the scheme 2 typing; the
// out-of-balance (89) is reported for both.
#include <array>
#include <cmath>
#include <vector>

#include "progress.hpp"
#include "result.hpp"
#include "spec.hpp"
#include "state_based.hpp"

namespace ccmpd::three_point_bending {

/// The scene's parameters with every default resolved (spec keys in docs/three_point_bending.md).
/// After a change of the bond state or typing: a Woodbury update of the last LU with the changed
/// rows (solver/woodbury.hpp), GMRES preconditioned by the last LU, or a fresh factorization.
enum class UpdateMode { woodbury, gmres, refactorize };
inline const char* update_mode_name(UpdateMode m) {
  return m == UpdateMode::woodbury ? "woodbury" : m == UpdateMode::gmres ? "gmres" : "refactorize";
}

struct Params {
  std::array<double, 2> A{}, B{}, C{};   // support A (pinned), B (roller), load point C
  double final_displacement = 0.0;       // |u_y(C)| at the last step (downward)
  int steps = 1;
  double crack_x = 0.0;                  // x of the pre-crack line (snapped to a cell-centre line)
  double crack_length = 0.0;             // from y = 0 upwards
  double G0 = 0.0;
  double s0 = 0.0;                       // critical stretch (fracture.s0 or from G0)
  double break_tolerance = 0.0;          // break every bond with s >= (1 - tol) s_max at once
  int max_events = 100000;               // bond-breaking re-solves in the whole run
  double seed_radius = 0.0;              // PD seed around the pre-crack tip
  double seed_fraction = 0.5;            // seed when the FEM field stretches a tip bond to this * s0
  bool scheme2 = true;                   // post-process with the scheme 2 typing (2 delta)
  UpdateMode update = UpdateMode::woodbury;  // how a changed K is solved (fracture.update)
  int update_rank = 600;                 // woodbury: most rows changed since the last factorization
  int update_new_rows = 0;               // woodbury: most rows one change may add, else refactorize
                                         // (0: update_rank / 2)
  int update_iterations = 8;             // gmres: GMRES preconditioned by the last LU, at most this
                                         // many iterations, else refactorize (0: always refactorize)
  std::vector<int> snapshot_steps;       // steps whose node fields go to the HDF5 file
};

Params params_from_spec(const Spec& spec);

/// Bonds cut by the pre-crack: the segment x = xc, 0 <= y <= a, strictly between the two nodes.
bool crosses_precrack(double xp, double yp, double xq, double yq, double xc, double a);

/// The node sets of the switching rule: every FEM node whose cell meets the disk of radius
/// `radius` around a PD node that has a bond broken during the run becomes PD, repeated until no
/// node changes (scheme 1: radius delta; scheme 2: 2 delta). Returns the new kinds.
std::vector<NodeKind> switch_nodes(const lps::Model& m, const std::vector<NodeKind>& kind,
                                   const std::vector<std::uint8_t>& has_broken, double radius);

/// e_r of (89): |F_A + F_B + F_C| / (|F_A| + |F_B| + |F_C|) (vertical reactions).
inline double out_of_balance_89(double FA, double FB, double FC) {
  const double d = std::fabs(FA) + std::fabs(FB) + std::fabs(FC);
  return d > 0.0 ? std::fabs(FA + FB + FC) / d : 0.0;
}

std::vector<Error> check(const Spec& spec);
Outcome<Result> run(const Spec& spec, Progress& progress);

/// Peak memory of run(), estimated before allocating (the resource guard, docs/stability.md): two
/// operators (scheme 1 and 2), each K, K_ff, K_fc and UMFPACK's copy (about 40 bytes per nonzero)
/// plus the LU factors (taken as 4 times the nonzeros of K, 8 bytes each); a state-based row
/// reaches 2 delta (nnz ~ 4 n S(2 delta)); per node the bond state (S bytes) and the fields.
double memory_bytes(const Spec& spec);

}  // namespace ccmpd::three_point_bending
