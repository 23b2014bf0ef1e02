#include "models/state_based_3d.hpp"

#include <algorithm>
#include <cmath>
#include <map>

#include "linalg/block_row.hpp"
#include "laws/coupling.hpp"
#include "laws/hex8_element.hpp"

namespace ccmpd::lps3d {

double critical_stretch(double G0, double E, double nu, double delta) {
  const double kappa = bulk_modulus(E, nu), mu = shear_modulus(E, nu);
  return std::sqrt(G0 / ((3.0 * mu + std::pow(0.75, 4) * (kappa - 5.0 * mu / 3.0)) * delta));
}

double critical_stretch_bond_based(double G0, double E, double nu, double delta) {
  return std::sqrt(5.0 * G0 / (9.0 * bulk_modulus(E, nu) * delta));
}

Stencil make_stencil(double delta, double dx) {
  Stencil st;
  const int reach = static_cast<int>(std::floor(delta / dx + 1e-9));
  const double lim = delta * (1.0 + 1e-9);
  for (int k = -reach; k <= reach; ++k)
    for (int j = -reach; j <= reach; ++j)
      for (int i = -reach; i <= reach; ++i) {
        if (i == 0 && j == 0 && k == 0) continue;
        const double r = dx * std::sqrt(static_cast<double>(i * i + j * j + k * k));
        if (r > lim) continue;
        st.off.push_back({i, j, k});
        st.r.push_back(r);
        st.M.push_back({i * dx / r, j * dx / r, k * dx / r});
      }
  st.opposite.assign(st.size(), -1);
  for (std::size_t s = 0; s < st.size(); ++s)
    for (std::size_t t = 0; t < st.size(); ++t)
      if (st.off[t][0] == -st.off[s][0] && st.off[t][1] == -st.off[s][1] && st.off[t][2] == -st.off[s][2])
        st.opposite[s] = static_cast<int>(t);
  return st;
}

Model Model::make(const mesh3d::HexMesh& mesh, double E, double nu, double delta, double omega,
                  const std::function<bool(std::size_t cell)>& cell_removed,
                  const std::function<bool(const std::array<double, 3>&, const std::array<double, 3>&)>& bond_cut) {
  Model m;
  m.mesh = mesh;
  m.E = E;
  m.nu = nu;
  m.delta = delta;
  m.omega = omega;
  m.kappa = bulk_modulus(E, nu);
  m.mu = shear_modulus(E, nu);
  m.V = mesh.dx * mesh.dx * mesh.dx;
  m.stencil = make_stencil(delta, mesh.dx);
  const std::size_t n = mesh.nodes(), nc = mesh.cells();
  m.kind.assign(n, NodeKind::fem);
  m.cell_active.assign(nc, 1);
  m.node_active.assign(n, 0);
  m.cell_ke.assign(nc, 0);
  std::map<std::array<long long, 3>, int> shapes;
  for (std::size_t c = 0; c < nc; ++c) {
    if (cell_removed && cell_removed(c)) m.cell_active[c] = 0;
    const auto q = mesh.cell_ijk(c);
    std::array<double, 3> h{};
    std::array<long long, 3> key{};
    for (std::size_t a = 0; a < 3; ++a) {
      h[a] = mesh.coord[a][q[a] + 1] - mesh.coord[a][q[a]];
      key[a] = std::llround(h[a] / mesh.dx * 1e9);
    }
    auto it = shapes.find(key);
    if (it == shapes.end()) {
      it = shapes.emplace(key, static_cast<int>(m.ke.size())).first;
      m.ke.push_back(hex8_stiffness(E, nu, h[0], h[1], h[2]));
    }
    m.cell_ke[c] = it->second;
    if (m.cell_active[c] == 0) continue;
    for (const auto& o : hex8_corners)
      m.node_active[mesh.index(q[0] + static_cast<std::size_t>(o[0]), q[1] + static_cast<std::size_t>(o[1]), q[2] + static_cast<std::size_t>(o[2]))] = 1;
  }
  for (std::size_t a = 0; a < 3; ++a) m.nc[a] = mesh.core_hi[a] - mesh.core_lo[a] + 1;
  const std::size_t ncore = m.nc[0] * m.nc[1] * m.nc[2], S = m.S();
  m.alive.assign(ncore * S, 0);
  m.mvol.assign(ncore, 0.0);
  m.initial_bond_volume.assign(ncore, 0.0);
  for (std::size_t p = 0; p < n; ++p) {
    const long c = m.core(p);
    if (c < 0 || m.node_active[p] == 0) continue;
    const auto xp = mesh.x(p);
    for (std::size_t s = 0; s < S; ++s) {
      const long q = m.neighbour(p, s);
      if (q < 0) continue;
      if (bond_cut && bond_cut(xp, mesh.x(static_cast<std::size_t>(q)))) continue;
      m.alive[static_cast<std::size_t>(c) * S + s] = 1;
      m.mvol[static_cast<std::size_t>(c)] += weighted_volume_term(omega, m.stencil.r[s], m.V);
      m.initial_bond_volume[static_cast<std::size_t>(c)] += m.V;
    }
  }
  return m;
}

long Model::core(std::size_t p) const {
  const auto q = mesh.ijk(p);
  std::array<std::size_t, 3> c{};
  for (std::size_t a = 0; a < 3; ++a) {
    if (q[a] < mesh.core_lo[a] || q[a] > mesh.core_hi[a]) return -1;
    c[a] = q[a] - mesh.core_lo[a];
  }
  return static_cast<long>(c[0] + nc[0] * (c[1] + nc[1] * c[2]));
}

long Model::neighbour(std::size_t p, std::size_t s) const {
  const auto q = mesh.ijk(p);
  std::array<std::size_t, 3> t{};
  for (std::size_t a = 0; a < 3; ++a) {
    const long v = static_cast<long>(q[a]) + stencil.off[s][a];
    if (v < static_cast<long>(mesh.core_lo[a]) || v > static_cast<long>(mesh.core_hi[a])) return -1;
    t[a] = static_cast<std::size_t>(v);
  }
  const std::size_t j = mesh.index(t[0], t[1], t[2]);
  return node_active[j] != 0 ? static_cast<long>(j) : -1;
}

bool Model::bond_alive(std::size_t p, std::size_t s) const {
  const long c = core(p);
  return c >= 0 && alive[static_cast<std::size_t>(c) * S() + s] != 0;
}

double Model::weighted_volume(std::size_t p) const {
  const long c = core(p);
  return c >= 0 ? mvol[static_cast<std::size_t>(c)] : 0.0;
}

void Model::cut(std::size_t p, std::size_t s) {
  const long c = core(p);
  if (c < 0 || alive[static_cast<std::size_t>(c) * S() + s] == 0) return;
  alive[static_cast<std::size_t>(c) * S() + s] = 0;
  mvol[static_cast<std::size_t>(c)] -= weighted_volume_term(omega, stencil.r[s], V);
  const long q = neighbour(p, s);
  if (q < 0) return;
  const long cq = core(static_cast<std::size_t>(q));
  const auto o = static_cast<std::size_t>(stencil.opposite[s]);
  if (cq >= 0 && alive[static_cast<std::size_t>(cq) * S() + o] != 0) {
    alive[static_cast<std::size_t>(cq) * S() + o] = 0;
    mvol[static_cast<std::size_t>(cq)] -= weighted_volume_term(omega, stencil.r[o], V);
  }
}

std::vector<double> Model::damage() const {
  std::vector<double> d(nodes(), 0.0);
  const std::size_t Sz = S();
  for (std::size_t p = 0; p < nodes(); ++p) {
    const long c = core(p);
    if (c < 0) continue;
    const auto cc = static_cast<std::size_t>(c);
    if (initial_bond_volume[cc] <= 0.0) continue;
    double a = 0.0;
    for (std::size_t s = 0; s < Sz; ++s)
      if (alive[cc * Sz + s] != 0) a += V;
    d[p] = 1.0 - a / initial_bond_volume[cc];
  }
  return d;
}

double bond_stretch(const Model& m, const std::vector<double>& u, std::size_t p, std::size_t s) {
  const auto q = static_cast<std::size_t>(m.neighbour(p, s));
  const auto& M = m.stencil.M[s];
  return (M[0] * (u[3 * q] - u[3 * p]) + M[1] * (u[3 * q + 1] - u[3 * p + 1]) + M[2] * (u[3 * q + 2] - u[3 * p + 2])) /
         m.stencil.r[s];
}

double dilatation(const Model& m, const std::vector<double>& u, std::size_t p) {
  const long c = m.core(p);
  if (c < 0) return 0.0;
  const auto cc = static_cast<std::size_t>(c);
  const double mp = m.mvol[cc];
  if (mp <= 0.0) return 0.0;
  const std::size_t S = m.S();
  double t = 0.0;
  for (std::size_t s = 0; s < S; ++s) {
    if (m.alive[cc * S + s] == 0) continue;
    t += lps_law::dilatation_term<3>(mp, m.omega, m.stencil.r[s], bond_stretch(m, u, p, s) * m.stencil.r[s], m.V);
  }
  return t;
}

namespace {

using Block = std::array<double, 9>;  // 3x3, row-major (row component, column component)

int corner_of(std::size_t di, std::size_t dj, std::size_t dk) {
  for (int a = 0; a < 8; ++a)
    if (hex8_corners[static_cast<std::size_t>(a)][0] == static_cast<int>(di) && hex8_corners[static_cast<std::size_t>(a)][1] == static_cast<int>(dj) &&
        hex8_corners[static_cast<std::size_t>(a)][2] == static_cast<int>(dk))
      return a;
  return -1;
}

// FEM row of node p: the Hex8 elements of the active cells around p (K_ab blocks, b = 0..7).
template <class Sink>
void visit_fem_row(const Model& m, std::size_t p, Sink&& sink) {
  const auto& mesh = m.mesh;
  const auto q = mesh.ijk(p);
  for (std::size_t dk = 0; dk < 2; ++dk)
    for (std::size_t dj = 0; dj < 2; ++dj)
      for (std::size_t di = 0; di < 2; ++di) {
        // cell (q - 1 + d): p is its corner (1 - d)
        if (q[0] + di < 1 || q[1] + dj < 1 || q[2] + dk < 1) continue;
        const std::size_t ci = q[0] + di - 1, cj = q[1] + dj - 1, ck = q[2] + dk - 1;
        if (ci + 1 >= mesh.n(0) || cj + 1 >= mesh.n(1) || ck + 1 >= mesh.n(2)) continue;
        const std::size_t c = mesh.cell_index(ci, cj, ck);
        if (m.cell_active[c] == 0) continue;
        const auto& ke = m.ke[static_cast<std::size_t>(m.cell_ke[c])];
        const auto a = static_cast<std::size_t>(corner_of(1 - di, 1 - dj, 1 - dk));
        for (std::size_t b = 0; b < 8; ++b) {
          const auto& o = hex8_corners[b];
          const std::size_t col = mesh.index(ci + static_cast<std::size_t>(o[0]), cj + static_cast<std::size_t>(o[1]), ck + static_cast<std::size_t>(o[2]));
          Block blk;
          for (std::size_t r = 0; r < 3; ++r)
            for (std::size_t t = 0; t < 3; ++t) blk[3 * r + t] = ke[(3 * a + r) * 24 + 3 * b + t];
          sink(col, blk);
        }
      }
}

// theta_k = sum_l g_kl . (u_l - u_k), g_kl = (3/m_k) omega |xi_kl| V M_kl, over k's alive bonds:
// each(l, g, M) for every neighbour l (the term g M), then each(k, 1, -sum g M) for k itself.
template <class Each>
void visit_dilatation(const Model& m, std::size_t k, Each&& each) {
  const std::size_t S = m.S();
  const auto ck = static_cast<std::size_t>(m.core(k));
  const double mk = m.mvol[ck];
  if (mk <= 0.0) return;
  std::array<double, 3> gs{0, 0, 0};
  for (std::size_t s = 0; s < S; ++s) {
    if (m.alive[ck * S + s] == 0) continue;
    const auto l = static_cast<std::size_t>(m.neighbour(k, s));
    const double g = 3.0 / mk * m.omega * m.stencil.r[s] * m.V;
    const auto& M = m.stencil.M[s];
    each(l, g, M);
    for (std::size_t t = 0; t < 3; ++t) gs[t] += g * M[t];
  }
  const std::array<double, 3> minus{-gs[0], -gs[1], -gs[2]};
  each(k, 1.0, minus);
}

// PD row of node i: F_i = -sum_j w [15 mu (1/m_i + 1/m_j) e_ij + c1 |xi| (theta_i/m_i + theta_j/m_j)] M_ij
// with w = omega V_i V_j and c1 = 3 kappa - 5 mu (t_ij + t_ji of the header, expanded). The pair
// terms go to sink(j, block); the dilatation terms to theta(k, a): F_i += a theta_k, a 3-vector,
// for k = each alive neighbour j and i itself (visit_dilatation gives theta_k).
template <class Sink, class Theta>
void visit_pd_row(const Model& m, std::size_t i, Sink&& sink, Theta&& theta) {
  const std::size_t S = m.S();
  const double c1 = 3.0 * m.kappa - 5.0 * m.mu;
  const double w = m.omega * m.V * m.V;
  const auto ci = static_cast<std::size_t>(m.core(i));
  const double mi = m.mvol[ci];
  std::array<double, 3> ai{0, 0, 0};
  Block diag{};
  for (std::size_t s = 0; s < S; ++s) {
    if (m.alive[ci * S + s] == 0) continue;
    const auto j = static_cast<std::size_t>(m.neighbour(i, s));
    const double mj = m.weighted_volume(j);
    const auto& M = m.stencil.M[s];
    const double r = m.stencil.r[s];
    const double k1 = w * 15.0 * m.mu * (1.0 / mi + 1.0 / mj);
    Block blk;
    for (std::size_t a = 0; a < 3; ++a)
      for (std::size_t b = 0; b < 3; ++b) {
        blk[3 * a + b] = -k1 * M[a] * M[b];
        diag[3 * a + b] += k1 * M[a] * M[b];
      }
    sink(j, blk);
    std::array<double, 3> aj{};
    for (std::size_t a = 0; a < 3; ++a) {
      ai[a] -= w * c1 * r * M[a] / mi;
      aj[a] = -w * c1 * r * M[a] / mj;
    }
    theta(j, aj);  // theta_j over j's own family
  }
  sink(i, diag);
  theta(i, ai);
}

// The PD row with its dilatation terms expanded into blocks: a theta_k = sum_l (a (x) g M) u_l.
template <class Sink>
void visit_pd_row(const Model& m, std::size_t i, Sink&& sink) {
  visit_pd_row(m, i, sink, [&](std::size_t k, const std::array<double, 3>& a) {
    visit_dilatation(m, k, [&](std::size_t l, double g, const std::array<double, 3>& M) {
      Block blk;
      for (std::size_t r = 0; r < 3; ++r)
        for (std::size_t t = 0; t < 3; ++t) blk[3 * r + t] = a[r] * g * M[t];
      sink(l, blk);
    });
  });
}

template <class Sink>
void visit_row(const Model& m, std::size_t p, Sink&& sink) {
  if (fem_term_enters_row(m.kind[p])) visit_fem_row(m, p, sink);
  if (pd_term_enters_row(m.kind[p]) && m.weighted_volume(p) > 0.0) visit_pd_row(m, p, sink);
}

}  // namespace

void assemble_row(const Model& m, std::size_t p, std::vector<RowBlock>& row) {
  BlockRowAccumulator<RowBlock> acc(row);
  visit_row(m, p, [&](std::size_t q, const Block& b) { acc.add(q, b); });
  acc.finish();
}

void assemble_row_split(const Model& m, std::size_t p, std::vector<RowBlock>& local, std::vector<DilatationWeight>& weights) {
  weights.clear();
  BlockRowAccumulator<RowBlock> acc(local);
  auto sink = [&](std::size_t q, const Block& b) { acc.add(q, b); };
  if (fem_term_enters_row(m.kind[p])) visit_fem_row(m, p, sink);
  if (pd_term_enters_row(m.kind[p]) && m.weighted_volume(p) > 0.0)
    visit_pd_row(m, p, sink, [&](std::size_t k, const std::array<double, 3>& a) { weights.push_back({k, a}); });
  acc.finish();
  std::sort(weights.begin(), weights.end(), [](const DilatationWeight& x, const DilatationWeight& y) { return x.k < y.k; });
}

void dilatation_terms(const Model& m, std::size_t k, std::vector<DilatationTerm>& terms) {
  terms.clear();
  if (m.core(k) < 0) return;
  visit_dilatation(m, k, [&](std::size_t l, double g, const std::array<double, 3>& M) {
    terms.push_back({l, {g * M[0], g * M[1], g * M[2]}});
  });
  std::sort(terms.begin(), terms.end(), [](const DilatationTerm& x, const DilatationTerm& y) { return x.l < y.l; });
}

std::vector<double> reactions_from_laws(const Model& m, const std::vector<double>& u) {
  const std::size_t n = m.nodes(), S = m.S();
  std::vector<double> theta(n, 0.0);
  for (std::size_t p = 0; p < n; ++p)
    if (m.core(p) >= 0) theta[p] = dilatation(m, u, p);
  std::vector<double> F(3 * n, 0.0);
#pragma omp parallel for schedule(dynamic, 256)
  for (long long pp = 0; pp < static_cast<long long>(n); ++pp) {
    const auto p = static_cast<std::size_t>(pp);
    std::array<double, 3> f{0, 0, 0};
    if (fem_term_enters_row(m.kind[p])) {
      visit_fem_row(m, p, [&](std::size_t q, const Block& b) {
        for (std::size_t r = 0; r < 3; ++r)
          for (std::size_t t = 0; t < 3; ++t) f[r] += b[3 * r + t] * u[3 * q + t];
      });
    }
    const double mp = m.weighted_volume(p);
    if (pd_term_enters_row(m.kind[p]) && mp > 0.0) {
      // f_i = V_i sum_j (t_ij + t_ji) M_ij V_j; F = -f.
      for (std::size_t s = 0; s < S; ++s) {
        if (!m.bond_alive(p, s)) continue;
        const auto q = static_cast<std::size_t>(m.neighbour(p, s));
        const double r = m.stencil.r[s];
        const double e = bond_stretch(m, u, p, s) * r;
        const double tij = lps_law::force_scalar<3>(m.kappa, m.mu, mp, m.omega, theta[p], r, e);
        const double tji = lps_law::force_scalar<3>(m.kappa, m.mu, m.weighted_volume(q), m.omega, theta[q], r, e);
        const double fs = m.V * (tij + tji) * m.V;
        for (std::size_t a = 0; a < 3; ++a) f[a] -= fs * m.stencil.M[s][a];
      }
    }
    for (std::size_t a = 0; a < 3; ++a) F[3 * p + a] = f[a];
  }
  return F;
}

double node_energy_density(const Model& m, const std::vector<double>& u, std::size_t p) {
  const std::size_t S = m.S();
  const double theta = dilatation(m, u, p);
  double dev = 0.0;
  for (std::size_t s = 0; s < S; ++s) {
    if (!m.bond_alive(p, s)) continue;
    const double d = bond_stretch(m, u, p, s) * m.stencil.r[s] - theta * m.stencil.r[s] / 3.0;
    dev += m.omega * d * d * m.V;
  }
  return lps_law::energy_density<3>(m.kappa, m.mu, m.weighted_volume(p), theta, dev);
}

CsrMatrix assemble(const Model& m) {
  // Two passes over the rows (count, then fill), each row gathered into a per-thread buffer: no
  // triplets and no per-node storage (the memory of the full 3D model is the limit).
  const std::size_t n = m.nodes();
  std::vector<long long> count(n, 0);
#pragma omp parallel
  {
    std::vector<RowBlock> row;
#pragma omp for schedule(dynamic, 256)
    for (long long p = 0; p < static_cast<long long>(n); ++p) {
      assemble_row(m, static_cast<std::size_t>(p), row);
      count[static_cast<std::size_t>(p)] = static_cast<long long>(row.size());
    }
  }
  CsrMatrix K(static_cast<Eigen::Index>(3 * n), static_cast<Eigen::Index>(3 * n));
  std::vector<long long> start(n + 1, 0);
  for (std::size_t p = 0; p < n; ++p) start[p + 1] = start[p] + 9 * count[p];
  K.resizeNonZeros(static_cast<Eigen::Index>(start[n]));
  auto* outer = K.outerIndexPtr();
  auto* inner = K.innerIndexPtr();
  double* val = K.valuePtr();
  for (std::size_t p = 0; p < n; ++p)
    for (std::size_t r = 0; r < 3; ++r) outer[3 * p + r] = static_cast<int>(start[p] + 3 * static_cast<long long>(r) * count[p]);
  outer[3 * n] = static_cast<int>(start[n]);
#pragma omp parallel
  {
    std::vector<RowBlock> row;
#pragma omp for schedule(dynamic, 256)
    for (long long pp = 0; pp < static_cast<long long>(n); ++pp) {
      const auto p = static_cast<std::size_t>(pp);
      assemble_row(m, p, row);
      for (std::size_t r = 0; r < 3; ++r) {
        long long pos = start[p] + 3 * static_cast<long long>(r) * count[p];
        for (const RowBlock& e : row)
          for (std::size_t t = 0; t < 3; ++t) {
            inner[pos] = static_cast<int>(3 * e.q + t);
            val[pos++] = e.b[3 * r + t];
          }
      }
    }
  }
  return K;
}

}  // namespace ccmpd::lps3d
