#include "models/bond_based_2d.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>

#ifdef _OPENMP
#include <omp.h>
#endif
#ifdef __linux__
#include <sys/mman.h>
#endif

#include "laws/bond_law.hpp"
#include "laws/coupling.hpp"
#include "laws/micromodulus.hpp"
#include "laws/q4_element.hpp"
#include "linalg/block_row.hpp"
#include "mesh/partial_area.hpp"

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


}  // namespace

int stencil_reach(const Model& m) {
  int r = 0;
  for (const Bond& b : m.bonds) r = std::max({r, std::abs(b.di), std::abs(b.dj)});
  return r;
}

Model Model::make(const UniformGrid& grid, std::vector<NodeKind> kind, double E, double nu, double thickness, double delta,
                  double alpha, double gamma, double E_pd) {
  Model m;
  m.grid = grid;
  m.kind = std::move(kind);
  m.E = E;
  m.nu = nu;
  m.thickness = thickness;
  m.delta = delta;
  m.alpha = alpha;
  m.gamma = gamma;
  m.c = micromodulus_2d(E_pd, m.delta, m.alpha) * gamma;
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
  // The same terms as the row visitor emits (each bond block |k u_q| and the diagonal block of a PD
  // row, the 16 element blocks of a FEM row), summed per row. PD rows in the bulk take the family
  // as linear offsets (no bounds checks): on table 9's largest case this was a quarter of the run
  // through the visitor on one thread.
  const auto nx = static_cast<long>(model.nx()), ny = static_cast<long>(model.ny());
  struct Full { long off; double kxx, kxy, kyy; };
  std::vector<Full> family;
  double dxx = 0, dxy = 0, dyy = 0;
  for (const Bond& b : model.bonds) {
    family.push_back({b.dj * nx + b.di, b.kxx, b.kxy, b.kyy});
    dxx += b.kxx; dxy += b.kxy; dyy += b.kyy;
  }
  const int reach = stencil_reach(model);
  const double* U = u.data();
  double ax = 0, ay = 0;
#pragma omp parallel for schedule(static) reduction(+ : ax, ay)
  for (long j = 0; j < ny; ++j) {
    for (long i = 0; i < nx; ++i) {
      const long p = j * nx + i;
      double sx = 0, sy = 0;
      if (pd_term_enters_row(model.kind[static_cast<std::size_t>(p)]) && family_inside(model, i, j, reach)) {
        for (const Full& b : family) {
          const double* uq = U + 2 * (p + b.off);
          sx += std::fabs(b.kxx * uq[0]) + std::fabs(b.kxy * uq[1]);
          sy += std::fabs(b.kxy * uq[0]) + std::fabs(b.kyy * uq[1]);
        }
        sx += std::fabs(dxx * U[2 * p]) + std::fabs(dxy * U[2 * p + 1]);
        sy += std::fabs(dxy * U[2 * p]) + std::fabs(dyy * U[2 * p + 1]);
      } else {
        visit_row(model, static_cast<std::size_t>(p), [&](std::size_t q, double b00, double b01, double b10, double b11) {
          sx += std::fabs(b00 * U[2 * q]) + std::fabs(b01 * U[2 * q + 1]);
          sy += std::fabs(b10 * U[2 * q]) + std::fabs(b11 * U[2 * q + 1]);
        });
      }
      ax += sx;
      ay += sy;
    }
  }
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

}  // namespace ccmpd::plate2d
