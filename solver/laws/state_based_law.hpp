#pragma once
// The linearized ordinary state-based peridynamic law (LPS; Silling 2010, Sarego et al. 2016),
// written once over the dimension d (2: plane stress, 3) as small pure functions:
//   m_i     = sum_j omega |xi|^2 V_j                                  (weighted volume)
//   theta_i = (d/m_i) sum_j omega |xi| e_ij V_j                        (dilatation)
//   t_ij    = (d kappa/m_i) omega theta_i |xi| + (a_d mu/m_i) omega (e_ij - theta_i |xi| / d)
//   W_i     = kappa theta_i^2 / 2 + (a_d mu / (2 m_i)) sum_j omega (e_ij - theta_i |xi| / d)^2 V_j
// with a_2 = 8, a_3 = 15 (so that t V = dW/de), kappa the plane-stress kappa' = E/(2(1 - nu)) in
// 2D and E/(3(1 - 2 nu)) in 3D, mu = E/(2(1 + nu)); V_j the partial area (2D, times the
// thickness where the model applies it) or volume (3D).
namespace ccmpd::lps_law {

/// a_d of the deviatoric term: 8 in 2D (plane stress), 15 in 3D.
template <int Dim>
constexpr double deviatoric_factor() {
  static_assert(Dim == 2 || Dim == 3);
  return Dim == 2 ? 8.0 : 15.0;
}

/// Shear modulus mu = E / (2 (1 + nu)).
inline double shear_modulus(double E, double nu) { return E / (2.0 * (1.0 + nu)); }

/// One bond's term of the weighted volume m_i = sum_j omega |xi|^2 V_j (Silling 2010, (4.6)).
inline double weighted_volume_term(double omega, double r, double V) { return omega * r * r * V; }

/// One bond's term of the dilatation theta_i = (d/m_i) sum_j omega |xi| e V_j.
template <int Dim>
double dilatation_term(double m, double omega, double r, double e, double V) {
  return static_cast<double>(Dim) / m * omega * r * e * V;
}

/// Scalar force state t = (d kappa/m) omega theta |xi| + (a_d mu/m) omega (e - theta |xi| / d).
template <int Dim>
double force_scalar(double kappa, double mu, double m, double omega, double theta, double r, double e) {
  return static_cast<double>(Dim) * kappa / m * omega * theta * r +
         deviatoric_factor<Dim>() * mu / m * omega * (e - theta * r / static_cast<double>(Dim));
}

/// Strain energy density W = kappa theta^2 / 2 + (a_d mu / (2 m)) dev_sum, with dev_sum the sum
/// over the family of omega (e_j - theta |xi_j| / d)^2 V_j.
template <int Dim>
double energy_density(double kappa, double mu, double m, double theta, double dev_sum) {
  return 0.5 * kappa * theta * theta + 0.5 * deviatoric_factor<Dim>() * mu / m * dev_sum;
}

}  // namespace ccmpd::lps_law
