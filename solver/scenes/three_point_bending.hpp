#pragma once
// Scene three_point_bending (Ongaro et al. 2021, section 5.1): a plate with a pre-crack, pinned at
// A, on a roller at B, a downward displacement imposed at C in steps; the crack grows by breaking
// state-based PD bonds (sequentially linear, Ni et al. 2019), FEM nodes switch to PD around broken
// bonds (scheme 1), and every step is also post-processed with the scheme 2 typing; the
// out-of-balance (89) is reported for both.
#include <array>
#include <vector>

#include "fracture/params.hpp"
#include "core/progress.hpp"
#include "spec/result.hpp"
#include "spec/spec.hpp"
#include "models/state_based.hpp"

namespace ccmpd::three_point_bending {

/// The scene's parameters with every default resolved (spec keys in docs/three_point_bending.md):
/// the driver's (fracture/params.hpp) and the geometry.
struct Params : fracture::Params {
  std::array<double, 2> A{}, B{}, C{};   // support A (pinned), B (roller), load point C
  double crack_x = 0.0;                  // x of the pre-crack line (snapped to a cell-centre line)
  double crack_length = 0.0;             // from y = 0 upwards
};

Params params_from_spec(const Spec& spec);

/// Bonds cut by the pre-crack: the segment x = xc, 0 <= y <= a, strictly between the two nodes.
bool crosses_precrack(double xp, double yp, double xq, double yq, double xc, double a);

/// The node sets of the switching rule: every FEM node whose cell meets the disk of radius
/// `radius` around a PD node that has a bond broken during the run becomes PD, repeated until no
/// node changes (scheme 1: radius delta; scheme 2: 2 delta). Returns the new kinds.
std::vector<NodeKind> switch_nodes(const lps::Model& m, const std::vector<NodeKind>& kind,
                                   const std::vector<std::uint8_t>& has_broken, double radius);

std::vector<Error> check(const Spec& spec);
Outcome<Result> run(const Spec& spec, Progress& progress);

/// Peak memory of run(), estimated before allocating (the resource guard, docs/stability.md): two
/// operators (scheme 1 and 2), each K, K_ff, K_fc and UMFPACK's copy (about 40 bytes per nonzero)
/// plus the LU factors (taken as 4 times the nonzeros of K, 8 bytes each); a state-based row
/// reaches 2 delta (nnz ~ 4 n S(2 delta)); per node the bond state (S bytes) and the fields.
double memory_bytes(const Spec& spec);

}  // namespace ccmpd::three_point_bending
