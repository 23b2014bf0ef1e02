#pragma once
// Peridynamic differential operator (Madenci, Barut & Futch 2016; Madenci et al. 2019) on the
// family of a node: second-order basis in 2D, Gaussian weight, alive bonds only (so a derivative
// never reaches across a crack).
#include <array>
#include <cmath>
#include <vector>

#include "state_based.hpp"

namespace ccmpd::pddo {

/// PDDO weight w(xi) = exp(-4 |xi|^2 / delta^2) (Madenci et al. 2016).
inline double gaussian_weight(double r, double delta) { return std::exp(-4.0 * r * r / (delta * delta)); }

/// First and second derivatives of both components at node p: for component k, entries
/// 5k + {0: d/dx, 1: d/dy, 2: d2/dx2, 3: d2/dxdy, 4: d2/dy2}. With the basis
/// P(xi) = (xi1, xi2, xi1^2/2, xi1 xi2, xi2^2/2) the PDDO functions g = w P^T A^-1,
/// A = sum_j w P P^T A_j, make sum_j g(xi_j) (u_j - u_i) A_j exact for quadratic u (the 2D second
/// order PDDO, orthogonality (Madenci 2016 eq. 20) on the discrete family). Zeros where A is singular.
std::array<double, 10> derivatives(const lps::Model& m, const std::vector<double>& u, std::size_t p);

/// D2(u) = |u1,xx| + |u1,yy| + |u1,xy| + |u2,xx| + |u2,yy| + |u2,xy|, eq. (90), per node.
std::vector<double> d2_indicator(const lps::Model& m, const std::vector<double>& u);

}  // namespace ccmpd::pddo
