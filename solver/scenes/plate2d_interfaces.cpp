#include "scenes/plate2d_interfaces.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>

#include "laws/bond_law.hpp"
#include "laws/micromodulus.hpp"
#include "laws/q4_element.hpp"
#include "mesh/partial_area.hpp"
#include "models/state_based.hpp"

namespace ccmpd::plate2d {

double traction_discrepancy_2d(double E, double alpha) {
  return 2.0 * E / (5.0 * std::numbers::pi) * (6.0 - alpha) / (7.0 - alpha);
}

std::array<double, 2> tau_num_b38(double E, double delta, double dx, double alpha,
                                  const std::function<std::array<double, 2>(double, double)>& u,
                                  double x0, double y0, int normal_axis) {
  const double c = micromodulus_2d(E, delta, alpha);
  const int reach = static_cast<int>(std::ceil(delta / dx + 0.5)) + 1;
  // Offsets across (n) and along (t) the interface; normal_axis 1: n = e2 (B.36)-(B.38), 0: n = e1.
  auto point = [&](double along, double across) {
    return normal_axis == 1 ? std::array<double, 2>{x0 + along, y0 + across} : std::array<double, 2>{x0 + across, y0 + along};
  };
  std::array<double, 2> tau{0.0, 0.0};
  // (B.36): PD nodes x0 - (k + 1/2) dx n within delta on the PD side.
  for (int k = 0; (k + 0.5) * dx < delta * (1 - 1e-12); ++k) {
    const auto xi_ = point(0.0, -(k + 0.5) * dx);
    const auto ui = u(xi_[0], xi_[1]);
    // (B.37): FEM nodes x0 + a dx t + (b + 1/2) dx n across it; those whose cells miss the disk
    // have A_j^(i) = 0 (no chi_delta cut-off: the family is every node whose cell meets the disk).
    for (int b = 0; b * dx < delta; ++b)
      for (int a = -reach; a <= reach; ++a) {
        const auto xj = point(a * dx, (b + 0.5) * dx);
        const double sx = xj[0] - xi_[0], sy = xj[1] - xi_[1];
        const double A = cell_partial_area(delta, dx, sx, sy);
        if (A <= 0.0) continue;
        const auto uj = u(xj[0], xj[1]);
        const double r = std::hypot(sx, sy);
        const double w = micromodulus_at(c, alpha, r) * A * dx;
        const double proj = sx * (uj[0] - ui[0]) + sy * (uj[1] - ui[1]);
        tau[0] += w * sx * proj;
        tau[1] += w * sy * proj;
      }
  }
  return tau;
}

double gamma_auto(double delta, double dx, double alpha) {
  // Table B.13, linear: u1 = 0, u2 = d (y - Y1)/(YB - Y1); B.2.1: x0 = 11.5, y0 = 24.125.
  const double d = 0.5, Y1 = 12.75, YB = 15.0, E = 1.0;
  auto u = [&](double, double y) { return std::array<double, 2>{0.0, d * (y - Y1) / (YB - Y1)}; };
  const double tau2_num = tau_num_b38(E, delta, dx, alpha, u, 11.5, 24.125)[1];
  const double tau2 = 9.0 * E / 8.0 * d / (YB - Y1);  // (B.30b) = t_2 = sigma_22 (B.29b), nu = 1/3
  return tau2 / tau2_num;
}

namespace {

// A FEM node's share of the cells that have PD corners (the sum of FEM rows over all nodes equals
// the sum of these shares: every element is self-equilibrated).
std::array<double, 2> fem_share(const Model& m, const std::vector<double>& u, long i, long j) {
  const auto nx = static_cast<long>(m.nx()), ny = static_cast<long>(m.ny());
  double fx = 0, fy = 0;
  for (long ej = j - 1; ej <= j; ++ej)
    for (long ei = i - 1; ei <= i; ++ei) {
      if (ei < 0 || ej < 0 || ei >= nx - 1 || ej >= ny - 1) continue;
      bool mixed = false;
      for (const auto& cr : q4_corners)
        mixed = mixed || m.kind[static_cast<std::size_t>((ej + cr[1]) * nx + ei + cr[0])] == NodeKind::pd;
      if (!mixed) continue;
      const int a = corner_of(static_cast<int>(i - ei), static_cast<int>(j - ej));
      for (int c = 0; c < 4; ++c) {
        const auto q = static_cast<std::size_t>((ej + q4_corners[c][1]) * nx + ei + q4_corners[c][0]);
        const auto r0 = static_cast<std::size_t>(16 * a + 2 * c);
        fx += m.ke[r0] * u[2 * q] + m.ke[r0 + 1] * u[2 * q + 1];
        fy += m.ke[r0 + 8] * u[2 * q] + m.ke[r0 + 9] * u[2 * q + 1];
      }
    }
  return {fx, fy};
}

// Calls share(p, i, j) for the nodes that can carry a share (within the stencil reach of the PD
// box, PD nodes deeper inside it excluded) and stores what it returns.
template <class Share>
std::vector<double> map_over_band(const Model& m, const std::vector<double>& u, Share&& share) {
  const auto nx = static_cast<long>(m.nx()), ny = static_cast<long>(m.ny());
  std::vector<double> b(2 * m.nodes(), 0.0);
  const int reach = stencil_reach(m);
  const long i0 = std::max(0L, static_cast<long>(m.pd_lo[0]) - reach - 1), i1 = std::min(nx - 1, static_cast<long>(m.pd_hi[0]) + reach + 1);
  const long j0 = std::max(0L, static_cast<long>(m.pd_lo[1]) - reach - 1), j1 = std::min(ny - 1, static_cast<long>(m.pd_hi[1]) + reach + 1);
  for (long j = j0; j <= j1; ++j)
    for (long i = i0; i <= i1; ++i) {
      const auto p = static_cast<std::size_t>(j * nx + i);
      const bool deep = i - reach > static_cast<long>(m.pd_lo[0]) && i + reach < static_cast<long>(m.pd_hi[0]) &&
                        j - reach > static_cast<long>(m.pd_lo[1]) && j + reach < static_cast<long>(m.pd_hi[1]);
      if (m.kind[p] == NodeKind::pd && deep) continue;  // no FEM family node
      const auto f = m.kind[p] == NodeKind::fem ? fem_share(m, u, i, j) : share(p, i, j);
      b[2 * p] = f[0];
      b[2 * p + 1] = f[1];
    }
  return b;
}

}  // namespace

std::vector<double> out_of_balance_map(const Model& m, const std::vector<double>& u) {
  const auto nx = static_cast<long>(m.nx()), ny = static_cast<long>(m.ny());
  // A PD node's share: its bonds to FEM nodes (PD-PD bonds cancel in pairs).
  return map_over_band(m, u, [&](std::size_t p, long i, long j) {
    double fx = 0, fy = 0;
    for (const Bond& bd : m.bonds) {
      const long ii = i + bd.di, jj = j + bd.dj;
      if (ii < 0 || jj < 0 || ii >= nx || jj >= ny) continue;
      const auto q = static_cast<std::size_t>(jj * nx + ii);
      if (m.kind[q] != NodeKind::fem) continue;
      const double ex = u[2 * p] - u[2 * q], ey = u[2 * p + 1] - u[2 * q + 1];
      fx += bd.kxx * ex + bd.kxy * ey;
      fy += bd.kxy * ex + bd.kyy * ey;
    }
    return std::array<double, 2>{fx, fy};
  });
}

std::vector<double> out_of_balance_map_state_based(const Model& m, const lps::Model& sm, const std::vector<double>& u) {
  const std::vector<double> theta = lps::dilatations(sm, u);
  const double hA = sm.thickness * sm.area();
  // A PD node's share: -h A_i sum over FEM j of (t_ij + t_ji) M_ij A_j^(i) (PD-PD pairs cancel).
  return map_over_band(m, u, [&](std::size_t p, long, long) {
    double fx = 0, fy = 0;
    for (std::size_t s = 0; s < sm.S(); ++s) {
      if (sm.alive[p * sm.S() + s] == 0) continue;
      const auto q = static_cast<std::size_t>(sm.neighbour(p, s));
      if (sm.kind[q] != NodeKind::fem) continue;
      const double e = lps::bond_stretch(sm, u, p, s) * sm.r[s];
      const double tij = lps_law::force_scalar<2>(sm.kappa, sm.mu, sm.mvol[p], sm.omega, theta[p], sm.r[s], e);
      const double tji = lps_law::force_scalar<2>(sm.kappa, sm.mu, sm.mvol[q], sm.omega, theta[q], sm.r[s], e);
      const double f = hA * (tij + tji) * sm.stencil[s].area;
      fx -= f * sm.Mx[s];
      fy -= f * sm.My[s];
    }
    return std::array<double, 2>{fx, fy};
  });
}

namespace {

// Second derivative d2 u_k / dx_a dx_b at a point, or nothing where the stencil straddles a kink
// or jump of the field (steps h and 2h disagree): (74)/(77) take the smooth part of the field.
std::optional<double> smooth_second(const ExpressionField& f, int k, int a, int b, const std::array<double, 3>& at, double h) {
  auto d2 = [&](double s) { return a == b ? f.derivative(k, a, 2, at, s) : f.mixed_second(k, a, b, at, s); };
  const double d1 = d2(h), d2h = d2(2 * h);
  const double U = std::fabs(f.value(k, at[0], at[1])) + std::fabs(f.value(k, at[0] + 2 * h, at[1] + 2 * h)) +
                   std::fabs(f.value(k, at[0] - 2 * h, at[1] - 2 * h));
  const double tol = 1e-2 * (std::fabs(d1) + std::fabs(d2h)) + 1e3 * std::numeric_limits<double>::epsilon() * (U + 1e-300) / (h * h);
  if (std::fabs(d1 - d2h) > tol) return std::nullopt;
  return d1;
}

}  // namespace

SegmentIntegral analytic_out_of_balance(const ExpressionField& f, int along, double position, double from, double to,
                                        double K, double delta, double thickness, double step) {
  SegmentIntegral out;
  // Distributional form (kinks and jumps included): the integrand is a derivative along Gamma, so
  // the integral is a difference of first derivatives at the ends of the segment.
  {
    const int t = along, o = 1 - along;
    auto at = [&](double s) { return along == 0 ? std::array<double, 3>{s, position, 0} : std::array<double, 3>{position, s, 0}; };
    auto d1 = [&](int k, int axis, double s) { return f.derivative(k, axis, 1, at(s), step / 8.0); };
    auto jump = [&](int k, int axis) { return d1(k, axis, to) - d1(k, axis, from); };
    // horizontal: (3/2 [u1,x] + [u2,y], [u1,y] + [u2,x]); vertical: ([u1,y] + [u2,x], [u1,x] + 3/2 [u2,y])
    const double e1 = along == 0 ? 1.5 * jump(0, t) + jump(1, o) : jump(0, t) + jump(1, o);
    const double e2 = along == 0 ? jump(0, o) + jump(1, t) : jump(0, o) + 1.5 * jump(1, t);
    out.F_distributional = {-thickness * K * delta * e1, -thickness * K * delta * e2};
  }
  // Midpoint rule; a sample whose stencil straddles a kink is split into 8 and only the split
  // samples that still straddle it are left out (their length is reported).
  const int n = std::max(2000, static_cast<int>(std::ceil((to - from) / step)));
  const double ds = (to - from) / n;
  const double h = 1e-3 * step;
  auto sample = [&](double t, double w) {
    const std::array<double, 3> at = along == 0 ? std::array<double, 3>{t, position, 0} : std::array<double, 3>{position, t, 0};
    const int ax = along;
    const auto u1_xy = smooth_second(f, 0, 0, 1, at, h), u2_xy = smooth_second(f, 1, 0, 1, at, h);
    const auto u1_tt = smooth_second(f, 0, ax, ax, at, h), u2_tt = smooth_second(f, 1, ax, ax, at, h);
    if (!u1_xy || !u2_xy || !u1_tt || !u2_tt) return false;
    // Horizontal (74): (3/2 u1,xx + u2,xy, u1,xy + u2,xx); vertical (77): (u1,yy + u2,xy, u1,xy + 3/2 u2,yy).
    const double e1 = along == 0 ? 1.5 * *u1_tt + *u2_xy : *u1_tt + *u2_xy;
    const double e2 = along == 0 ? *u1_xy + *u2_tt : *u1_xy + 1.5 * *u2_tt;
    out.F[0] -= thickness * K * delta * e1 * w;
    out.F[1] -= thickness * K * delta * e2 * w;
    return true;
  };
  for (int s = 0; s < n; ++s) {
    if (sample(from + (s + 0.5) * ds, ds)) continue;
    for (int q = 0; q < 8; ++q)
      if (!sample(from + (s + (q + 0.5) / 8.0) * ds, ds / 8.0)) out.excluded += ds / 8.0;
  }
  return out;
}

}  // namespace ccmpd::plate2d
