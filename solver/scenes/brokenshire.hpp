#pragma once
// Scene brokenshire (Ongaro et al. 2021, section 5.2): the Brokenshire torsion test of a notched
// prism. The paper's figure 20 with the geometry is missing; the standard literature geometry is
// used (docs/brokenshire.md): a L x W x H = 400 x 100 x 100 mm prism with a notch at mid-length,
// at 45 degrees to the axis, 25 mm deep and 5 mm wide, cut into the top face; three corners of the
// bottom face supported (B, C, D), the fourth (A) pushed down (u_z imposed in steps). Hex8 FEM on a
// structured mesh with a uniform core (dx) graded outside; 3D linearized state-based PD in the
// core; the crack grows by breaking bonds (sequentially linear, Ni et al. 2019), FEM nodes switch
// to PD around broken bonds (scheme 1), and every step is post-processed with the scheme 2 typing;
// e_r (91) is reported for both.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "fracture/params.hpp"
#include "core/progress.hpp"
#include "spec/result.hpp"
#include "spec/spec.hpp"
#include "models/state_based_3d.hpp"

namespace ccmpd::brokenshire {

/// The scene's parameters with every default resolved (spec keys in docs/brokenshire.md): the
/// driver's (fracture/params.hpp) and the geometry.
struct Params : fracture::Params {
  std::array<double, 3> size{};            // L, W, H (grid.size)
  double dx = 0.0;                         // core spacing = grid.dx / grid.resolution
  double delta = 0.0;                      // m * dx (m given) or horizon
  std::array<double, 3> core_min{}, core_max{};
  double growth = 1.2, h_max = 0.0;        // grading outside the core
  std::array<double, 3> notch_centre{};    // a point of the notch mid-plane on the notched face
  double notch_angle_deg = 45.0;           // trace on the top face: direction (cos a, -sin a, 0)
  double notch_depth = 0.0, notch_width = 0.0;
  std::array<std::array<double, 3>, 4> corner{};  // A (loaded), B, C, D (supported)
};

Params params_from_spec(const Spec& spec);

/// The discretisation `run` uses (what `ccmpd validate` prints): dx = grid.dx / grid.resolution,
/// delta = m dx (m given) or the horizon as given, m = delta / dx. Spec::horizon and Spec::m are
/// the common values before the resolution factor.
struct Discretisation {
  double dx = 0.0, horizon = 0.0, m = 0.0;
};
Discretisation resolved_discretisation(const Spec& spec);

/// The notch mid-plane's unit normal n = (sin a, cos a, 0) and signed distance n . (x - c).
std::array<double, 3> notch_normal(const Params& p);
double notch_distance(const Params& p, const std::array<double, 3>& x);

/// Cell removed for the notch: its centre within max(w/2, (hx |n_x| + hy |n_y|)/2) of the
/// mid-plane (so that the removed band always separates the two sides) and above H - depth.
bool notch_removes_cell(const Params& p, const std::array<double, 3>& centre, const std::array<double, 3>& h);

/// Bond cut by the notch: its ends on opposite sides of the mid-plane, crossing above H - depth.
bool notch_cuts_bond(const Params& p, const std::array<double, 3>& a, const std::array<double, 3>& b);

/// Distance from x to the notch tip line (the notch's bottom edge, inside the prism).
double distance_to_notch_tip(const Params& p, const std::array<double, 3>& x);

/// The switching rule in 3D: every FEM node within `radius` of a PD node that has a bond broken
/// during the run becomes PD (repeated until no node changes), where `allowed` (the PD zone must
/// stay two horizons inside the uniform core); `blocked` counts the nodes refused.
std::vector<NodeKind> switch_nodes(const lps3d::Model& m, const std::vector<NodeKind>& kind, const std::vector<std::uint8_t>& has_broken,
                                   const std::vector<std::uint8_t>& allowed, double radius, std::size_t& blocked);

std::vector<Error> check(const Spec& spec);
Outcome<Result> run(const Spec& spec, Progress& progress);

}  // namespace ccmpd::brokenshire
