#pragma once
// The interface analysis of the plate2d scene (sections 4.2 and appendix B): the numerical nonlocal
// traction (B.38) and gamma (B.39), the leading coefficient of the traction discrepancy (72)/(75),
// the analytical out-of-balance (74)/(77) of a straight interface segment, and the per-node
// out-of-balance map.
#include <array>
#include <functional>
#include <vector>

#include "core/expression.hpp"
#include "models/bond_based_2d.hpp"

namespace ccmpd::lps {
struct Model;
}

namespace ccmpd::plate2d {

/// Numerical nonlocal traction (B.38) across a horizontal interface at x0 = (x0, y0), normal e2,
/// with the node sets (B.36) (PD column below) and (B.37) (FEM nodes above whose cells meet the
/// horizon): sum_i sum_j lambda(|xi|) xi (x) xi (u_j - u_i) A_j^(i) dx, with c from (A.31), no gamma.
/// normal_axis = 0: the vertical interface of Fig. B.28b (normal e1, PD row to the left).
std::array<double, 2> tau_num_b38(double E, double delta, double dx, double alpha,
                                  const std::function<std::array<double, 2>(double, double)>& u,
                                  double x0, double y0, int normal_axis = 1);

/// gamma = tau_2 / tau_2^num (B.39) for the linear field of table B.13 (u2 = d (y - Y1)/(YB - Y1),
/// d = 0.5, Y1 = 12.75, YB = 15) at x0 = (11.5, 24.125), where tau_2 = t_2 = 9E/8 du2/dy (B.29b,
/// nu = 1/3). Depends only on m = delta/dx and alpha; full double precision.
double gamma_auto(double delta, double dx, double alpha);

/// Leading coefficient of the traction discrepancy (72)/(75): 2E/(5 pi) (6 - alpha)/(7 - alpha).
double traction_discrepancy_2d(double E, double alpha);

/// Per-node out-of-balance map b (2 values per node): FEM node -> its share of the elements that
/// have both FEM and PD corners; PD node -> its bonds to FEM nodes. sum_i b_i = sum_i F_i exactly
/// (elements and PD-PD bonds are self-equilibrated), and b vanishes away from the interface.
std::vector<double> out_of_balance_map(const Model& model, const std::vector<double>& u);

/// The same map for the state-based rows: a PD node's share is -h A_i sum over FEM nodes j of
/// (t_ij + t_ji) M_ij A_j^(i) (the contract's state-based convention); FEM shares as above.
std::vector<double> out_of_balance_map_state_based(const Model& model, const lps::Model& lps_model,
                                                   const std::vector<double>& u);

/// (74)/(77) over one straight interface segment.
struct SegmentIntegral {
  std::array<double, 2> F{0, 0};  // leading term of (74)/(77)
  double excluded = 0;            // length left out near kinks
  std::array<double, 2> F_distributional{0, 0};  // the same with kinks and jumps of u included
};

/// (74) for a horizontal segment (axis 0 along it), (77) for a vertical one (axis 1):
/// F ~ - integral over Gamma of 2E/(5 pi) (6-alpha)/(7-alpha) delta (...) dl, times the thickness.
SegmentIntegral analytic_out_of_balance(const ExpressionField& f, int along, double position, double from, double to,
                                        double K, double delta, double thickness, double step);

}  // namespace ccmpd::plate2d
