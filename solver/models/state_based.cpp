#include "models/state_based.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "linalg/block_row.hpp"
#include "laws/coupling.hpp"
#include "laws/q4_element.hpp"

namespace ccmpd::lps {

double critical_stretch(double G0, double E, double nu, double delta) {
  const double kappa = bulk_modulus_2d(E, nu), mu = shear_modulus(E, nu);
  const double pi = std::numbers::pi;
  return std::sqrt(G0 / ((6.0 / pi * mu + 16.0 / (9.0 * pi * pi) * (kappa - 2.0 * mu)) * delta));
}

double critical_stretch_bond_based(double G0, double E, double delta) {
  return std::sqrt(4.0 * std::numbers::pi * G0 / (9.0 * E * delta));
}

Model Model::make(const UniformGrid& grid, double E, double nu, double thickness, double delta, double omega) {
  Model m;
  m.grid = grid;
  m.E = E;
  m.nu = nu;
  m.thickness = thickness;
  m.delta = delta;
  m.omega = omega;
  m.kappa = bulk_modulus_2d(E, nu);
  m.mu = shear_modulus(E, nu);
  m.stencil = family_stencil(delta, grid.dx);
  const std::size_t S = m.stencil.size();
  m.opposite.assign(S, -1);
  for (std::size_t s = 0; s < S; ++s) {
    const double xx = m.stencil[s].di * grid.dx, yy = m.stencil[s].dj * grid.dx;
    m.r.push_back(std::hypot(xx, yy));
    m.Mx.push_back(xx / m.r.back());
    m.My.push_back(yy / m.r.back());
    for (std::size_t t = 0; t < S; ++t)
      if (m.stencil[t].di == -m.stencil[s].di && m.stencil[t].dj == -m.stencil[s].dj) m.opposite[s] = static_cast<int>(t);
  }
  const std::size_t n = grid.nodes();
  m.kind.assign(n, NodeKind::fem);
  m.alive.assign(n * S, 0);
  for (std::size_t p = 0; p < n; ++p)
    for (std::size_t s = 0; s < S; ++s) m.alive[p * S + s] = m.neighbour(p, s) >= 0 ? 1 : 0;
  m.cell_active.assign((grid.n[0] - 1) * (grid.n[1] - 1), 1);
  m.ke = q4_plane_stress_stiffness(E, nu, thickness);
  m.update_weighted_volumes();
  return m;
}

long Model::neighbour(std::size_t p, std::size_t s) const {
  const long i = static_cast<long>(p % nx()) + stencil[s].di, j = static_cast<long>(p / nx()) + stencil[s].dj;
  if (i < 0 || j < 0 || i >= static_cast<long>(nx()) || j >= static_cast<long>(ny())) return -1;
  return j * static_cast<long>(nx()) + i;
}

void Model::cut(std::size_t p, std::size_t s) {
  const long q = neighbour(p, s);
  const std::size_t Sz = S();
  if (alive[p * Sz + s] == 0) return;
  alive[p * Sz + s] = 0;
  mvol[p] -= weighted_volume_term(omega, r[s], stencil[s].area);
  if (q >= 0) {
    const auto qq = static_cast<std::size_t>(q);
    const auto o = static_cast<std::size_t>(opposite[s]);
    alive[qq * Sz + o] = 0;
    mvol[qq] -= weighted_volume_term(omega, r[o], stencil[o].area);
  }
}

void Model::update_weighted_volumes() {
  const std::size_t n = nodes(), Sz = S();
  mvol.assign(n, 0.0);
  for (std::size_t p = 0; p < n; ++p)
    for (std::size_t s = 0; s < Sz; ++s)
      if (alive[p * Sz + s] != 0) mvol[p] += weighted_volume_term(omega, r[s], stencil[s].area);
}

double bond_stretch(const Model& m, const std::vector<double>& u, std::size_t p, std::size_t s) {
  const auto q = static_cast<std::size_t>(m.neighbour(p, s));
  return (m.Mx[s] * (u[2 * q] - u[2 * p]) + m.My[s] * (u[2 * q + 1] - u[2 * p + 1])) / m.r[s];
}

std::vector<double> dilatations(const Model& m, const std::vector<double>& u) {
  const std::size_t n = m.nodes(), S = m.S();
  std::vector<double> theta(n, 0.0);
#pragma omp parallel for schedule(static)
  for (long long pp = 0; pp < static_cast<long long>(n); ++pp) {
    const auto p = static_cast<std::size_t>(pp);
    if (m.mvol[p] <= 0.0) continue;
    double t = 0.0;
    for (std::size_t s = 0; s < S; ++s) {
      if (m.alive[p * S + s] == 0) continue;
      const double e = bond_stretch(m, u, p, s) * m.r[s];
      t += lps_law::dilatation_term<2>(m.mvol[p], m.omega, m.r[s], e, m.stencil[s].area);
    }
    theta[p] = t;
  }
  return theta;
}

namespace {

constexpr int corner_of(int di, int dj) { return dj == 0 ? di : 3 - di; }

// FEM row of node p: F_p += B u_q for the Q4 cells around p that are active.
template <class Sink>
void visit_fem_row(const Model& m, std::size_t p, Sink&& sink) {
  const auto nx = static_cast<long>(m.nx()), ny = static_cast<long>(m.ny());
  const long i = static_cast<long>(p % m.nx()), j = static_cast<long>(p / m.nx());
  for (long ej = j - 1; ej <= j; ++ej)
    for (long ei = i - 1; ei <= i; ++ei) {
      if (ei < 0 || ej < 0 || ei >= nx - 1 || ej >= ny - 1) continue;
      if (m.cell_active[static_cast<std::size_t>(ej * (nx - 1) + ei)] == 0) continue;
      const int a = corner_of(static_cast<int>(i - ei), static_cast<int>(j - ej));
      for (int b = 0; b < 4; ++b) {
        const auto q = static_cast<std::size_t>((ej + q4_corners[b][1]) * nx + ei + q4_corners[b][0]);
        const auto r0 = static_cast<std::size_t>(16 * a + 2 * b);
        sink(q, m.ke[r0], m.ke[r0 + 1], m.ke[r0 + 8], m.ke[r0 + 9]);
      }
    }
}

// PD row of node i: F_i = -sum_j w_ij [8 mu (1/m_i + 1/m_j) e_ij + c1 |xi| (theta_i/m_i + theta_j/m_j)] M_ij
// with w_ij = h A_i omega A_j^(i) and c1 = 2 kappa' - 4 mu (t_ij + t_ji of the header, expanded);
// theta_k = sum_l g_kl . (u_l - u_k), g_kl = (2/m_k) omega |xi_kl| A_l^(k) M_kl.
template <class Sink>
void visit_pd_row(const Model& m, std::size_t i, Sink&& sink) {
  const std::size_t S = m.S();
  const double hA = m.thickness * m.area();
  const double c1 = 2.0 * m.kappa - 4.0 * m.mu;
  // theta_k's gradient: emits a * g_kl^T for each l and -a * (sum g_kl)^T on k.
  auto theta_terms = [&](std::size_t k, double ax, double ay) {
    double gx = 0, gy = 0;
    const double mk = m.mvol[k];
    for (std::size_t s = 0; s < S; ++s) {
      if (m.alive[k * S + s] == 0) continue;
      const auto l = static_cast<std::size_t>(m.neighbour(k, s));
      const double g = 2.0 / mk * m.omega * m.r[s] * m.stencil[s].area;
      const double bx = g * m.Mx[s], by = g * m.My[s];
      sink(l, ax * bx, ax * by, ay * bx, ay * by);
      gx += bx;
      gy += by;
    }
    sink(k, -ax * gx, -ax * gy, -ay * gx, -ay * gy);
  };
  const double mi = m.mvol[i];
  double aix = 0, aiy = 0;  // coefficient vector of theta_i
  double dxx = 0, dxy = 0, dyy = 0;
  for (std::size_t s = 0; s < S; ++s) {
    if (m.alive[i * S + s] == 0) continue;
    const auto j = static_cast<std::size_t>(m.neighbour(i, s));
    const double mj = m.mvol[j];
    const double w = hA * m.omega * m.stencil[s].area;
    const double Mx = m.Mx[s], My = m.My[s];
    // Direct: -k1 M M^T (u_j - u_i).
    const double k1 = w * 8.0 * m.mu * (1.0 / mi + 1.0 / mj);
    sink(j, -k1 * Mx * Mx, -k1 * Mx * My, -k1 * My * Mx, -k1 * My * My);
    dxx += k1 * Mx * Mx; dxy += k1 * Mx * My; dyy += k1 * My * My;
    aix -= w * c1 * m.r[s] * Mx / mi;
    aiy -= w * c1 * m.r[s] * My / mi;
    // theta_j over j's own family.
    theta_terms(j, -w * c1 * m.r[s] * Mx / mj, -w * c1 * m.r[s] * My / mj);
  }
  sink(i, dxx, dxy, dxy, dyy);
  theta_terms(i, aix, aiy);
}

template <class Sink>
void visit_row(const Model& m, std::size_t p, Sink&& sink) {
  if (fem_term_enters_row(m.kind[p])) visit_fem_row(m, p, sink);
  if (pd_term_enters_row(m.kind[p]) && m.mvol[p] > 0.0) visit_pd_row(m, p, sink);
}

}  // namespace

std::vector<double> reactions_from_laws(const Model& m, const std::vector<double>& u) {
  const std::size_t n = m.nodes(), S = m.S();
  const std::vector<double> theta = dilatations(m, u);
  std::vector<double> F(2 * n, 0.0);
  const double hA = m.thickness * m.area();
#pragma omp parallel for schedule(static)
  for (long long pp = 0; pp < static_cast<long long>(n); ++pp) {
    const auto p = static_cast<std::size_t>(pp);
    double fx = 0, fy = 0;
    if (fem_term_enters_row(m.kind[p])) {
      visit_fem_row(m, p, [&](std::size_t q, double b00, double b01, double b10, double b11) {
        fx += b00 * u[2 * q] + b01 * u[2 * q + 1];
        fy += b10 * u[2 * q] + b11 * u[2 * q + 1];
      });
    }
    if (pd_term_enters_row(m.kind[p]) && m.mvol[p] > 0.0) {
      // f_i = h A_i sum_j (t_ij + t_ji) M_ij A_j^(i); F = -f.
      for (std::size_t s = 0; s < S; ++s) {
        if (m.alive[p * S + s] == 0) continue;
        const auto q = static_cast<std::size_t>(m.neighbour(p, s));
        const double e = bond_stretch(m, u, p, s) * m.r[s];
        const double tij = lps_law::force_scalar<2>(m.kappa, m.mu, m.mvol[p], m.omega, theta[p], m.r[s], e);
        const double tji = lps_law::force_scalar<2>(m.kappa, m.mu, m.mvol[q], m.omega, theta[q], m.r[s], e);
        const double f = hA * (tij + tji) * m.stencil[s].area;
        fx -= f * m.Mx[s];
        fy -= f * m.My[s];
      }
    }
    F[2 * p] = fx;
    F[2 * p + 1] = fy;
  }
  return F;
}

std::vector<double> imposed_displacement_reactions(const UniformGrid& grid, const std::vector<NodeKind>& kind, double E,
                                                   double nu, double thickness, double delta, const std::vector<double>& u) {
  Model m = Model::make(grid, E, nu, thickness, delta);
  m.kind = kind;
  return reactions_from_laws(m, u);
}

double node_energy_density(const Model& m, const std::vector<double>& u, std::size_t p) {
  const std::size_t S = m.S();
  double theta = 0;
  for (std::size_t s = 0; s < S; ++s)
    if (m.alive[p * S + s] != 0)
      theta += lps_law::dilatation_term<2>(m.mvol[p], m.omega, m.r[s], bond_stretch(m, u, p, s) * m.r[s], m.stencil[s].area);
  double dev = 0;
  for (std::size_t s = 0; s < S; ++s) {
    if (m.alive[p * S + s] == 0) continue;
    const double d = bond_stretch(m, u, p, s) * m.r[s] - 0.5 * theta * m.r[s];
    dev += m.omega * d * d * m.stencil[s].area;
  }
  return lps_law::energy_density<2>(m.kappa, m.mu, m.mvol[p], theta, dev);
}

void assemble_row(const Model& m, std::size_t p, std::vector<RowBlock>& row) {
  row.clear();
  visit_row(m, p, [&](std::size_t q, double b00, double b01, double b10, double b11) { row.push_back({q, {b00, b01, b10, b11}}); });
  sort_and_merge_blocks(row);
}

CsrMatrix assemble(const Model& m) {
  const std::size_t n = m.nodes();
  using Entry = RowBlock;
  auto gather = [&](std::size_t p, std::vector<Entry>& row) { assemble_row(m, p, row); };
  // Rows are gathered once into per-node buffers (PD rows are few), then written in place.
  std::vector<std::vector<Entry>> rows(n);
#pragma omp parallel for schedule(dynamic, 256)
  for (long long p = 0; p < static_cast<long long>(n); ++p) gather(static_cast<std::size_t>(p), rows[static_cast<std::size_t>(p)]);
  CsrMatrix K(static_cast<Eigen::Index>(2 * n), static_cast<Eigen::Index>(2 * n));
  long long nnz = 0;
  for (const auto& r : rows) nnz += 4 * static_cast<long long>(r.size());
  K.resizeNonZeros(static_cast<Eigen::Index>(nnz));
  auto* outer = K.outerIndexPtr();
  auto* inner = K.innerIndexPtr();
  double* val = K.valuePtr();
  long long pos = 0;
  for (std::size_t p = 0; p < n; ++p) {
    const auto len = static_cast<long long>(rows[p].size());
    outer[2 * p] = static_cast<int>(pos);
    outer[2 * p + 1] = static_cast<int>(pos + 2 * len);
    long long a = pos, b = pos + 2 * len;
    for (const Entry& e : rows[p]) {
      inner[a] = static_cast<int>(2 * e.q); val[a++] = e.b[0];
      inner[a] = static_cast<int>(2 * e.q + 1); val[a++] = e.b[1];
      inner[b] = static_cast<int>(2 * e.q); val[b++] = e.b[2];
      inner[b] = static_cast<int>(2 * e.q + 1); val[b++] = e.b[3];
    }
    pos += 4 * len;
  }
  outer[2 * n] = static_cast<int>(pos);
  return K;
}

}  // namespace ccmpd::lps
