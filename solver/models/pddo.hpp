#pragma once
// Peridynamic differential operator (Madenci, Barut & Futch 2016; Madenci et al. 2019) on the
// family of a node: second-order basis in 2D (5 monomials) and 3D (9 monomials), Gaussian weight,
// alive bonds only (so a derivative never reaches across a crack or a notch).
#include <array>
#include <cmath>
#include <vector>

#include "models/state_based.hpp"
#include "models/state_based_3d.hpp"

namespace ccmpd::pddo {

/// PDDO weight w(xi) = exp(-4 |xi|^2 / delta^2) (Madenci et al. 2016).
inline double gaussian_weight(double r, double delta) { return std::exp(-4.0 * r * r / (delta * delta)); }

/// First and second derivatives of both components at node p: for component k, entries
/// 5k + {0: d/dx, 1: d/dy, 2: d2/dx2, 3: d2/dxdy, 4: d2/dy2}. With the basis
/// P(xi) = (xi1, xi2, xi1^2/2, xi1 xi2, xi2^2/2) (evaluated on xi/delta for conditioning, in 2D and
/// 3D alike) the PDDO functions g = w P^T A^-1, A = sum_j w P P^T A_j, make sum_j g(xi_j) (u_j - u_i) A_j
/// exact for quadratic u (the 2D second order PDDO, orthogonality (Madenci 2016 eq. 20) on the
/// discrete family). Zeros where A is singular. One implementation serves both bases (pddo.cpp).
std::array<double, 10> derivatives(const lps::Model& m, const std::vector<double>& u, std::size_t p);

/// D2(u) = |u1,xx| + |u1,yy| + |u1,xy| + |u2,xx| + |u2,yy| + |u2,xy|, eq. (90), per node.
std::vector<double> d2_indicator(const lps::Model& m, const std::vector<double>& u);
/// D2(u) of nodes [first, last) only (entry p - first for node p): a rank's share of the field.
std::vector<double> d2_indicator(const lps::Model& m, const std::vector<double>& u, std::size_t first, std::size_t last);

/// 3D: first and second derivatives of the three components at mesh node p of the 3D model, over
/// the alive bonds of its family on the uniform core: for component k, entries
/// 9k + {0: d/dx, 1: d/dy, 2: d/dz, 3: d2/dx2, 4: d2/dy2, 5: d2/dz2, 6: d2/dxdy, 7: d2/dydz,
/// 8: d2/dzdx}. Basis P(xi) = (xi1, xi2, xi3, xi1^2/2, xi2^2/2, xi3^2/2, xi1 xi2, xi2 xi3, xi3 xi1)
/// (evaluated on xi/delta for conditioning), weight w = exp(-4 |xi|^2/delta^2) V_j (full volumes,
/// V_j = dx^3), A = sum_j w P P^T, d = A^-1 sum_j w P (u_j - u_i): exact for quadratic u wherever A
/// is regular (also at one-sided surface families). Zeros outside the core or where A is singular
/// (e.g. delta = dx: six neighbours cannot fix nine coefficients).
std::array<double, 27> derivatives_3d(const lps3d::Model& m, const std::vector<double>& u, std::size_t p);

/// 3D generalisation of (90): D2(u) = sum over the components k = 1..3 of |u_k,xx| + |u_k,yy| +
/// |u_k,zz| + |u_k,xy| + |u_k,yz| + |u_k,zx| (each mixed derivative once, as in 2D), per mesh node
/// (0 outside the uniform core).
std::vector<double> d2_indicator_3d(const lps3d::Model& m, const std::vector<double>& u);
/// D2(u) of (90) for either model (what the crack driver calls).
inline std::vector<double> d2_indicator(const lps3d::Model& m, const std::vector<double>& u) { return d2_indicator_3d(m, u); }
/// The 3D D2(u) of nodes [first, last) only (entry p - first for node p).
std::vector<double> d2_indicator(const lps3d::Model& m, const std::vector<double>& u, std::size_t first, std::size_t last);

}  // namespace ccmpd::pddo
