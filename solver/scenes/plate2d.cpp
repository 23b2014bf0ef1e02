#include "scenes/plate2d.hpp"

#include "core/elapsed.hpp"
#include "core/stability.hpp"

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>

#ifdef _OPENMP
#include <omp.h>
#endif
#ifdef __linux__
#include <sys/mman.h>
#endif

#include "linalg/block_row.hpp"
#include "laws/bond_law.hpp"
#include "laws/coupling.hpp"
#include "core/expression.hpp"
#include "laws/micromodulus.hpp"
#include "mesh/partial_area.hpp"
#include "laws/q4_element.hpp"
#include "models/state_based.hpp"

namespace ccmpd::plate2d {

namespace {


/// Bond block k = h A_i lambda(|xi|) A_j^(i) xi (x) xi with lambda = c / |xi|^alpha (A.29) and
/// A_i = dx^2: the term of F_i = A_i sum_j lambda xi (x) xi (u_i - u_j) A_j^(i) for one family node.
Bond bond_block(int di, int dj, double dx, double c, double alpha, double delta, double thickness) {
  const double xx = di * dx, yy = dj * dx;
  const double r = std::hypot(xx, yy);
  const double w = thickness * dx * dx * micromodulus_at(c, alpha, r) * cell_partial_area(delta, dx, xx, yy);
  return {di, dj, w * xx * xx, w * xx * yy, w * yy * yy};
}

// Local corner index (q4_corners) of the node at (di, dj) in {0, 1}^2 relative to the cell origin.
constexpr int corner_of(int di, int dj) { return dj == 0 ? di : 3 - di; }

// Calls sink(q, b00, b01, b10, b11) for every 2x2 block of node row p of the coupled stiffness
// (F_p += B u_q). Row-oriented: the matrix-free product, the CSR assembly and the tests share it.
template <class Sink>
void visit_row(const Model& m, std::size_t p, Sink&& sink) {
  const auto nx = static_cast<long>(m.nx()), ny = static_cast<long>(m.ny());
  const long i = static_cast<long>(p % m.nx()), j = static_cast<long>(p / m.nx());
  if (fem_term_enters_row(m.kind[p])) {
    // Every cell is a Q4 element; it enters only the rows of its FEM corners.
    for (long ej = j - 1; ej <= j; ++ej)
      for (long ei = i - 1; ei <= i; ++ei) {
        if (ei < 0 || ej < 0 || ei >= nx - 1 || ej >= ny - 1) continue;
        const int a = corner_of(static_cast<int>(i - ei), static_cast<int>(j - ej));
        for (int b = 0; b < 4; ++b) {
          const auto q = static_cast<std::size_t>((ej + q4_corners[b][1]) * nx + ei + q4_corners[b][0]);
          const auto r0 = static_cast<std::size_t>(16 * a + 2 * b);
          sink(q, m.ke[r0], m.ke[r0 + 1], m.ke[r0 + 8], m.ke[r0 + 9]);
        }
      }
  }
  if (pd_term_enters_row(m.kind[p])) {
    // F_p = sum_j k_j (u_p - u_j) over the family (FEM or PD nodes).
    double dxx = 0, dxy = 0, dyy = 0;
    for (const Bond& bd : m.bonds) {
      const long ii = i + bd.di, jj = j + bd.dj;
      if (ii < 0 || jj < 0 || ii >= nx || jj >= ny) continue;
      sink(static_cast<std::size_t>(jj * nx + ii), -bd.kxx, -bd.kxy, -bd.kxy, -bd.kyy);
      dxx += bd.kxx; dxy += bd.kxy; dyy += bd.kyy;
    }
    sink(p, dxx, dxy, dxy, dyy);
  }
}

// A PD node whose whole family lies inside the grid (always so for specs that pass check()).
bool family_inside(const Model& m, long i, long j, int reach) {
  return i - reach >= 0 && j - reach >= 0 && i + reach < static_cast<long>(m.nx()) && j + reach < static_cast<long>(m.ny());
}

// Asks for transparent huge pages on a large fresh buffer (Linux, THP in "madvise" mode): first
// touch of fresh pages dominates assembling a GB-sized CSR on these machines.
void advise_huge_pages(void* data, std::size_t bytes) {
#ifdef __linux__
  const std::uintptr_t huge = 2u << 20;
  const auto begin = (reinterpret_cast<std::uintptr_t>(data) + huge - 1) & ~(huge - 1);
  const auto end = (reinterpret_cast<std::uintptr_t>(data) + bytes) & ~(huge - 1);
  if (end > begin) (void)madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
#else
  (void)data;
  (void)bytes;
#endif
}

int stencil_reach(const Model& m) {
  int r = 0;
  for (const Bond& b : m.bonds) r = std::max({r, std::abs(b.di), std::abs(b.dj)});
  return r;
}

}  // namespace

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

Model Model::from_spec(const Spec& spec, double gamma) {
  Model m;
  m.grid = UniformGrid::make(2, spec.size, spec.dx);
  m.kind = classify_box(m.grid, spec.pd_min, spec.pd_max);
  m.E = spec.material.E;
  m.nu = spec.material.nu;
  m.thickness = spec.material.thickness;
  m.delta = spec.horizon;
  m.alpha = spec.pd_model.alpha;
  m.gamma = gamma;
  m.c = micromodulus_2d(spec.material.E_pd.value_or(m.E), m.delta, m.alpha) * gamma;
  m.ke = q4_plane_stress_stiffness(m.E, m.nu, m.thickness);
  // Interior PD nodes share one stencil of partial areas: computed once.
  for (const auto& s : family_stencil(m.delta, m.grid.dx))
    m.bonds.push_back(bond_block(s.di, s.dj, m.grid.dx, m.c, m.alpha, m.delta, m.thickness));
  m.pd_lo = {m.nx(), m.ny()};
  m.pd_hi = {0, 0};
  for (std::size_t p = 0; p < m.nodes(); ++p) {
    if (m.kind[p] != NodeKind::pd) continue;
    const std::size_t i = p % m.nx(), j = p / m.nx();
    m.pd_lo = {std::min(m.pd_lo[0], i), std::min(m.pd_lo[1], j)};
    m.pd_hi = {std::max(m.pd_hi[0], i), std::max(m.pd_hi[1], j)};
  }
  return m;
}

std::vector<double> apply_stiffness_reference(const Model& model, const std::vector<double>& u) {
  std::vector<double> F(2 * model.nodes(), 0.0);
  for (std::size_t p = 0; p < model.nodes(); ++p) {
    double fx = 0, fy = 0;
    visit_row(model, p, [&](std::size_t q, double b00, double b01, double b10, double b11) {
      fx += b00 * u[2 * q] + b01 * u[2 * q + 1];
      fy += b10 * u[2 * q] + b11 * u[2 * q + 1];
    });
    F[2 * p] = fx;
    F[2 * p + 1] = fy;
  }
  return F;
}

std::array<double, 2> abs_product_sum(const Model& model, const std::vector<double>& u) {
  double ax = 0, ay = 0;
  for (std::size_t p = 0; p < model.nodes(); ++p)
    visit_row(model, p, [&](std::size_t q, double b00, double b01, double b10, double b11) {
      ax += std::fabs(b00 * u[2 * q]) + std::fabs(b01 * u[2 * q + 1]);
      ay += std::fabs(b10 * u[2 * q]) + std::fabs(b11 * u[2 * q + 1]);
    });
  return {ax, ay};
}

std::vector<double> apply_stiffness(const Model& m, const std::vector<double>& u) {
  const auto nx = static_cast<long>(m.nx()), ny = static_cast<long>(m.ny());
  std::vector<double> F(2 * m.nodes(), 0.0);
  // FEM rows of nodes with all four cells: one 3x3 stencil of 2x2 blocks (sum over the cells).
  std::array<std::array<double, 4>, 9> fem{};
  for (int ej = -1; ej <= 0; ++ej)
    for (int ei = -1; ei <= 0; ++ei) {
      const int a = corner_of(-ei, -ej);
      for (int b = 0; b < 4; ++b) {
        const int oi = ei + q4_corners[b][0], oj = ej + q4_corners[b][1];
        auto& blk = fem[static_cast<std::size_t>((oj + 1) * 3 + oi + 1)];
        const auto r0 = static_cast<std::size_t>(16 * a + 2 * b);
        blk[0] += m.ke[r0]; blk[1] += m.ke[r0 + 1]; blk[2] += m.ke[r0 + 8]; blk[3] += m.ke[r0 + 9];
      }
    }
  // PD rows in the bulk: pairs (+xi, -xi) share their block: F_p = sum k (2 u_p - u_{p+o} - u_{p-o}).
  struct Half { long off; double kxx, kxy, kyy; };
  std::vector<Half> half;
  for (const Bond& b : m.bonds)
    if (b.dj > 0 || (b.dj == 0 && b.di > 0)) half.push_back({b.dj * nx + b.di, b.kxx, b.kxy, b.kyy});
  const int reach = stencil_reach(m);
  const double* U = u.data();
#pragma omp parallel for schedule(dynamic, 8)
  for (long j = 0; j < ny; ++j) {
    for (long i = 0; i < nx; ++i) {
      const long p = j * nx + i;
      double fx = 0, fy = 0;
      const NodeKind kind = m.kind[static_cast<std::size_t>(p)];
      const bool fast_fem = fem_term_enters_row(kind) && i > 0 && j > 0 && i < nx - 1 && j < ny - 1;
      const bool fast_pd = pd_term_enters_row(kind) && family_inside(m, i, j, reach);
      if (fast_fem) {
        for (int oj = -1; oj <= 1; ++oj)
          for (int oi = -1; oi <= 1; ++oi) {
            const auto& blk = fem[static_cast<std::size_t>((oj + 1) * 3 + oi + 1)];
            const long q = p + oj * nx + oi;
            fx += blk[0] * U[2 * q] + blk[1] * U[2 * q + 1];
            fy += blk[2] * U[2 * q] + blk[3] * U[2 * q + 1];
          }
      }
      if (fast_pd) {
        const double ux2 = 2 * U[2 * p], uy2 = 2 * U[2 * p + 1];
        for (const Half& h : half) {
          const double ex = ux2 - U[2 * (p + h.off)] - U[2 * (p - h.off)];
          const double ey = uy2 - U[2 * (p + h.off) + 1] - U[2 * (p - h.off) + 1];
          fx += h.kxx * ex + h.kxy * ey;
          fy += h.kxy * ex + h.kyy * ey;
        }
      }
      if (!fast_fem && !fast_pd) {
        visit_row(m, static_cast<std::size_t>(p), [&](std::size_t q, double b00, double b01, double b10, double b11) {
          fx += b00 * U[2 * q] + b01 * U[2 * q + 1];
          fy += b10 * U[2 * q] + b11 * U[2 * q + 1];
        });
      }
      F[static_cast<std::size_t>(2 * p)] = fx;
      F[static_cast<std::size_t>(2 * p + 1)] = fy;
    }
  }
  return F;
}

Eigen::SparseMatrix<double, Eigen::RowMajor> assemble_stiffness(const Model& m) {
  using SpMat = Eigen::SparseMatrix<double, Eigen::RowMajor>;
  const std::size_t n = m.nodes();
  struct Entry { std::size_t q; double b[4]; };
  // Row p's distinct columns in ascending order, blocks summed. The visitor emits a PD row in
  // stencil order (ascending column, the diagonal last) and a FEM row as at most 16 blocks.
  auto gather = [&](std::size_t p, std::vector<Entry>& row) {
    row.clear();
    visit_row(m, p, [&](std::size_t q, double b00, double b01, double b10, double b11) {
      row.push_back({q, {b00, b01, b10, b11}});
    });
    if (m.kind[p] == NodeKind::pd) {
      // Move the diagonal (last) to its place; columns are otherwise distinct and ascending.
      const Entry diag = row.back();
      auto pos = std::lower_bound(row.begin(), row.end() - 1, diag.q, [](const Entry& e, std::size_t q) { return e.q < q; });
      std::move_backward(pos, row.end() - 1, row.end());
      *pos = diag;
      return;
    }
    sort_and_merge_blocks(row);
  };
  // Pass 1: distinct nodes per row (2 dof rows per node, 2 columns per distinct node).
  const auto nx = static_cast<long>(m.nx()), ny = static_cast<long>(m.ny());
  std::vector<long long> len(n, 0);
  {
    std::vector<Entry> row;
#pragma omp parallel for schedule(dynamic, 4096) firstprivate(row)
    for (long long p = 0; p < static_cast<long long>(n); ++p) {
      const auto sp = static_cast<std::size_t>(p);
      if (m.kind[sp] == NodeKind::pd) {
        const long i = static_cast<long>(sp % m.nx()), j = static_cast<long>(sp / m.nx());
        long long c = 1;
        for (const Bond& bd : m.bonds) c += (i + bd.di >= 0 && j + bd.dj >= 0 && i + bd.di < nx && j + bd.dj < ny);
        len[sp] = c;
      } else {
        gather(sp, row);
        len[sp] = static_cast<long long>(row.size());
      }
    }
  }
  SpMat K(static_cast<Eigen::Index>(2 * n), static_cast<Eigen::Index>(2 * n));
  long long nnz = 0;
  for (auto l : len) nnz += 4 * l;
  K.resizeNonZeros(static_cast<Eigen::Index>(nnz));
  advise_huge_pages(K.valuePtr(), static_cast<std::size_t>(nnz) * sizeof(double));
  advise_huge_pages(K.innerIndexPtr(), static_cast<std::size_t>(nnz) * sizeof(int));
  auto* outer = K.outerIndexPtr();
  long long pos = 0;
  for (std::size_t p = 0; p < n; ++p) {
    outer[2 * p] = static_cast<int>(pos);
    outer[2 * p + 1] = static_cast<int>(pos + 2 * len[p]);
    pos += 4 * len[p];
  }
  outer[2 * n] = static_cast<int>(pos);
  // Pass 2: write each node's two CSR rows in place (rows never overlap: no locks).
  auto* inner = K.innerIndexPtr();
  double* val = K.valuePtr();
  {
    std::vector<Entry> row;
#pragma omp parallel for schedule(dynamic, 4096) firstprivate(row)
    for (long long p = 0; p < static_cast<long long>(n); ++p) {
      gather(static_cast<std::size_t>(p), row);
      const auto sp = static_cast<std::size_t>(p);
      long long a = outer[2 * sp], b = outer[2 * sp + 1];
      for (const Entry& e : row) {
        inner[a] = static_cast<int>(2 * e.q); val[a++] = e.b[0];
        inner[a] = static_cast<int>(2 * e.q + 1); val[a++] = e.b[1];
        inner[b] = static_cast<int>(2 * e.q); val[b++] = e.b[2];
        inner[b] = static_cast<int>(2 * e.q + 1); val[b++] = e.b[3];
      }
    }
  }
  return K;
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
      const double tij = lps::force_scalar(sm.kappa, sm.mu, sm.mvol[p], sm.omega, theta[p], sm.r[s], e);
      const double tji = lps::force_scalar(sm.kappa, sm.mu, sm.mvol[q], sm.omega, theta[q], sm.r[s], e);
      const double f = hA * (tij + tji) * sm.stencil[s].area;
      fx -= f * sm.Mx[s];
      fy -= f * sm.My[s];
    }
    return std::array<double, 2>{fx, fy};
  });
}

std::vector<Error> check(const Spec& spec) {
  std::vector<Error> errors;
  const double delta = spec.horizon, tol = 1e-9 * spec.dx;
  const auto grid = UniformGrid::make(2, spec.size, spec.dx);
  auto num = [](double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.12g", v);
    return std::string(b);
  };
  const char* before_side[2] = {"to its left (x)", "below it (y)"};
  const char* after_side[2] = {"to its right (x)", "above it (y)"};
  for (std::size_t k = 0; k < 2; ++k) {
    const std::string ks = std::to_string(k);
    const double lo = spec.pd_min[k], hi = spec.pd_max[k];
    // The last node may fall short of L (contract): the family must fit inside the nodes.
    const double L = grid.coord(grid.n[k] - 1);
    const std::size_t before = errors.size();
    if (lo > hi) errors.push_back({"/pd_region/max/" + ks, "must not be below pd_region.min/" + ks});
    if (lo < -tol || lo > L + tol) errors.push_back({"/pd_region/min/" + ks, "lies outside the grid nodes [0, " + num(L) + "]"});
    if (hi < -tol || hi > L + tol) errors.push_back({"/pd_region/max/" + ks, "lies outside the grid nodes [0, " + num(L) + "]"});
    if (errors.size() != before) continue;
    if (hi - lo < delta - tol)
      errors.push_back({"/pd_region/max/" + ks, "the PD region must be at least one horizon (" + num(delta) + ") long along axis " + ks});
    if (lo - delta < -tol)
      errors.push_back({"/pd_region/min/" + ks, std::string("needs at least one horizon (") + num(delta) + ") of CCM " + before_side[k]});
    if (hi + delta > L + tol)
      errors.push_back({"/pd_region/max/" + ks, std::string("needs at least one horizon (") + num(delta) + ") of CCM " + after_side[k] +
                                                    "; the last node is at " + num(L)});
  }
  if (!errors.empty()) return errors;
  // Some node lies in the box on each axis (checked arithmetically, without building the grid: a
  // hostile or absurd grid must reach the resource guard, not allocate here).
  for (std::size_t k = 0; k < 2; ++k)
    if (std::ceil((spec.pd_min[k] - tol) / spec.dx) > std::floor((spec.pd_max[k] + tol) / spec.dx)) {
      errors.push_back({"/pd_region", "contains no grid node"});
      break;
    }
  return errors;
}

double memory_bytes(const Spec& spec) {
  const auto grid = UniformGrid::make(2, spec.size, spec.dx);
  const auto n = static_cast<double>(grid.nodes());
  double per_node = 4 * 2 * 8.0 + 3 * 4.0;  // u, F, coordinates, map; three kind arrays
  if (spec.pd_model.type == PdModelType::state_based) {
    const double S = static_cast<double>(family_stencil(spec.horizon, spec.dx).size());
    per_node += S + 3 * 8.0;  // alive bonds, m, theta, one more 2-vector of scratch
  }
  return n * per_node * 1.25;  // allocator slack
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

struct SegmentIntegral {
  std::array<double, 2> F{0, 0};  // leading term of (74)/(77)
  double excluded = 0;            // length left out near kinks
  std::array<double, 2> F_distributional{0, 0};  // the same with kinks and jumps of u included
};

// (74) for a horizontal segment (axis 0 along it), (77) for a vertical one (axis 1):
// F ~ - integral over Gamma of 2E/(5 pi) (6-alpha)/(7-alpha) delta (...) dl, times the thickness.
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

}  // namespace

Outcome<Result> run(const Spec& spec, Progress& progress) {
  const auto t0 = Clock::now();
  Result r;
  const auto tg = Clock::now();
  const bool state_based = spec.pd_model.type == PdModelType::state_based;
  // gamma (B.39) belongs to the bond-based model; the state-based model has none (contract).
  const double gamma = state_based ? 1.0
                       : spec.pd_model.gamma ? *spec.pd_model.gamma
                                             : gamma_auto(spec.horizon, spec.dx, spec.pd_model.alpha);
  const double gamma_s = seconds_since(tg);
  const auto tm = Clock::now();
  const Model model = Model::from_spec(spec, gamma);
  std::optional<lps::Model> lps_model;  // state-based: LPS rows (solver/state_based.hpp), omega = 1
  if (state_based) {
    lps_model = lps::Model::make(model.grid, model.E, model.nu, model.thickness, model.delta, 1.0);
    lps_model->kind = model.kind;
  }
  const double model_s = seconds_since(tm);
  auto field = ExpressionField::compile(spec.displacement.u, spec.displacement.params);
  if (!field) return field.errors();
  if (!state_based && std::fabs(model.nu - 1.0 / 3.0) > 1e-12) {
    char nu[32];
    std::snprintf(nu, sizeof nu, "%.17g", model.nu);
    r.warnings.push_back(std::string("bond-based PD in 2D has nu = 1/3 (A.20, A.28) but material.nu = ") + nu +
                         ": the PD and FEM models are inconsistent (tractions across a straight interface no longer "
                         "balance for linear fields, and solved linear patch tests fail)");
  }

  progress.report(0.05, "imposing the displacement field");
  const auto tu = Clock::now();
  const std::size_t n = model.nodes();
  std::vector<double> u(2 * n);
  int threads = 1;
#ifdef _OPENMP
  threads = omp_get_max_threads();
#endif
  std::vector<ExpressionField> copies;  // muparser is not thread-safe: one copy per thread
  for (int t = 0; t < threads; ++t) copies.push_back(field->clone());
#pragma omp parallel for schedule(static)
  for (long long p = 0; p < static_cast<long long>(n); ++p) {
    int t = 0;
#ifdef _OPENMP
    t = omp_get_thread_num();
#endif
    const ExpressionField& local = copies[static_cast<std::size_t>(t)];
    const auto sp = static_cast<std::size_t>(p);
    const double x = model.x(sp), y = model.y(sp);
    u[2 * sp] = local.value(0, x, y);
    u[2 * sp + 1] = local.value(1, x, y);
  }
  const double field_s = seconds_since(tu);

  // An imposed-displacement scene needs only K u: no factorization, no solve.
  progress.report(0.3, "reactions F = K u");
  const auto ta = Clock::now();
  std::vector<double> F = state_based ? lps::reactions_from_laws(*lps_model, u) : apply_stiffness(model, u);
  const double apply_s = seconds_since(ta);

  r.scene = spec.scene;
  r.nodes = n;
  r.horizon = model.delta;
  r.m = spec.m;
  r.dx = model.grid.dx;
  if (!state_based) r.gamma = gamma;
  r.pd_nodes = static_cast<std::size_t>(std::count(model.kind.begin(), model.kind.end(), NodeKind::pd));
  r.reactions = std::move(F);
  summarise_reactions(r, 2);

  progress.report(0.7, "out-of-balance map");
  const auto tb = Clock::now();
  std::vector<double> b = state_based ? out_of_balance_map_state_based(model, *lps_model, u) : out_of_balance_map(model, u);
  // Buckets: the four sides of Gamma and the four corner zones (within delta + dx of a corner).
  const double dx = model.grid.dx;
  const double X0 = model.grid.coord(model.pd_lo[0]) - dx / 2, X1 = model.grid.coord(model.pd_hi[0]) + dx / 2;
  const double Y0 = model.grid.coord(model.pd_lo[1]) - dx / 2, Y1 = model.grid.coord(model.pd_hi[1]) + dx / 2;
  const double zone = model.delta + dx;
  std::array<std::array<double, 2>, 4> side_sum{}, corner_sum{};  // sides: bottom, top, left, right
  std::array<std::size_t, 4> side_nodes{}, corner_nodes{};        // corners: ll, lr, ul, ur
  for (std::size_t p = 0; p < n; ++p) {
    if (b[2 * p] == 0.0 && b[2 * p + 1] == 0.0) continue;
    const double x = model.x(p), y = model.y(p);
    const bool nearX0 = std::fabs(x - X0) <= zone, nearX1 = std::fabs(x - X1) <= zone;
    const bool nearY0 = std::fabs(y - Y0) <= zone, nearY1 = std::fabs(y - Y1) <= zone;
    int corner = -1;
    if (nearY0 && nearX0) corner = 0;
    else if (nearY0 && nearX1) corner = 1;
    else if (nearY1 && nearX0) corner = 2;
    else if (nearY1 && nearX1) corner = 3;
    if (corner >= 0) {
      corner_sum[corner][0] += b[2 * p]; corner_sum[corner][1] += b[2 * p + 1]; ++corner_nodes[corner];
      continue;
    }
    const double d[4] = {std::fabs(y - Y0), std::fabs(y - Y1), std::fabs(x - X0), std::fabs(x - X1)};
    const int side = static_cast<int>(std::min_element(d, d + 4) - d);
    side_sum[side][0] += b[2 * p]; side_sum[side][1] += b[2 * p + 1]; ++side_nodes[side];
  }
  const double map_s = seconds_since(tb);

  progress.report(0.8, "interfaces and (74)/(77)");
  const auto ti = Clock::now();
  const double K = traction_discrepancy_2d(model.E, model.alpha);
  const char* side_names[4] = {"bottom", "top", "left", "right"};
  const double pos[4] = {Y0, Y1, X0, X1};
  const double nrm[4][2] = {{0, -1}, {0, 1}, {-1, 0}, {1, 0}};
  std::array<double, 2> F_total{0, 0};
  for (int s = 0; s < 4; ++s) {
    InterfaceReport itf;
    const int along = s < 2 ? 0 : 1;
    itf.position = pos[s];
    itf.normal = {nrm[s][0], nrm[s][1]};
    itf.extent = along == 0 ? std::vector<double>{X0, X1} : std::vector<double>{Y0, Y1};
    itf.extra["side"] = side_names[s];
    if (!state_based) {  // (74)/(77) are the bond-based leading terms
      const auto an = analytic_out_of_balance(*field, along, pos[s], itf.extent[0], itf.extent[1], K, model.delta,
                                              model.thickness, std::fmin(dx, model.delta) / 4);
      itf.extra["F_analytical"] = an.F;
      itf.extra["F_analytical_excluded_length"] = an.excluded;
      itf.extra["F_analytical_distributional"] = an.F_distributional;
      F_total[0] += an.F[0];
      F_total[1] += an.F[1];
    }
    itf.extra["out_of_balance"] = side_sum[static_cast<std::size_t>(s)];
    itf.extra["out_of_balance_nodes"] = side_nodes[static_cast<std::size_t>(s)];
    r.interfaces.push_back(itf);
  }
  if (!state_based) r.F_analytical = std::vector<double>{F_total[0], F_total[1]};
  nlohmann::json corners = nlohmann::json::array();
  const char* corner_names[4] = {"lower_left", "lower_right", "upper_left", "upper_right"};
  const double cpos[4][2] = {{X0, Y0}, {X1, Y0}, {X0, Y1}, {X1, Y1}};
  for (std::size_t c = 0; c < 4; ++c)
    corners.push_back({{"corner", corner_names[c]}, {"position", {cpos[c][0], cpos[c][1]}},
                       {"out_of_balance", corner_sum[c]}, {"nodes", corner_nodes[c]}});
  r.extra["corners"] = corners;
  const double interfaces_s = seconds_since(ti);

  r.coordinates.resize(2 * n);
  r.node_kind.resize(n);
  for (std::size_t p = 0; p < n; ++p) {
    r.coordinates[2 * p] = model.x(p);
    r.coordinates[2 * p + 1] = model.y(p);
    r.node_kind[p] = static_cast<int>(model.kind[p]);
  }
  r.node_out_of_balance = std::move(b);
  if (!state_based) r.extra["micromodulus_c"] = model.c;
  r.extra["pd_model"] = state_based ? "state_based (linearized LPS, omega = 1, solver/state_based.hpp)" : "bond_based";
  r.extra["operator"] = "matrix-free";
  r.extra["family_size"] = model.bonds.size();
  {
    // Rounding floor of e_r (docs/stability.md). The LPS rows are estimated with the bond-based
    // stencil of the same grid (same family; a row also reaches the families of its neighbours'
    // dilatations, hence 4 S terms instead of 2 S).
    const auto abs_terms = abs_product_sum(model, u);
    const std::size_t terms = (state_based ? 4 : 2) * model.bonds.size() + 18;
    r.extra["numerics"] = no_solve_numerics({abs_terms[0], abs_terms[1]}, r.sum_abs_F, terms);
    if (state_based) r.extra["numerics"]["e_r_floor_note"] = "state-based rows estimated with the bond-based stencil magnitudes";
  }
  if (spec.material.E_pd) r.extra["E_pd"] = *spec.material.E_pd;
  r.extra["thickness_convention"] = "FEM and PD rows both carry the thickness h (PD: h A_i sum_j ...)";
  r.timings.assemble_s = apply_s;
  r.timings.more["apply_s"] = apply_s;
  r.timings.more["gamma_s"] = gamma_s;
  r.timings.more["model_s"] = model_s;
  r.timings.more["field_s"] = field_s;
  r.timings.more["map_s"] = map_s;
  r.timings.more["interfaces_s"] = interfaces_s;
  r.timings.more["threads"] = threads;
  r.timings.total_s = seconds_since(t0);
  progress.report(1.0, "done");
  return r;
}

}  // namespace ccmpd::plate2d
