#include "mesh/mesh3d.hpp"

#include <algorithm>
#include <cmath>

namespace ccmpd::mesh3d {

namespace {

// Spacings of a graded run of total length D starting next to a cell of size dx: h_k = dx g^k,
// capped at h_max, as many as fit best, then scaled so that they sum to D exactly.
std::vector<double> graded_run(double D, double dx, double growth, double h_max) {
  std::vector<double> h;
  if (D <= 1e-12 * dx) return h;
  double sum = 0.0, next = dx;
  while (sum < D) {
    next = std::min(next * growth, std::max(h_max, dx));
    h.push_back(next);
    sum += next;
  }
  // Drop the last spacing when that leaves the run closer to D without stretching a spacing past
  // the cap.
  const double cap = std::max(h_max, dx) * (1.0 + 1e-9);
  if (h.size() > 1 && std::fabs(sum - h.back() - D) < std::fabs(sum - D) &&
      *std::max_element(h.begin(), h.end() - 1) * D / (sum - h.back()) <= cap) {
    sum -= h.back();
    h.pop_back();
  }
  for (double& v : h) v *= D / sum;
  return h;
}

}  // namespace

std::vector<double> graded_axis(double L, double core_min, double core_max, double dx, double growth, double h_max,
                                std::size_t& core_first, std::size_t& core_last) {
  const double tol = 1e-9 * dx;
  double lo = std::clamp(core_min, 0.0, L), hi = std::clamp(core_max, 0.0, L);
  if (hi < lo) std::swap(lo, hi);
  // The core: whole cells from lo covering hi, clipped to L; what is left beyond it is graded (a
  // remainder shorter than dx becomes one short cell outside the core).
  if (lo < dx - tol) lo = 0.0;
  auto cells = static_cast<std::size_t>(std::ceil((hi - lo) / dx - 1e-9));
  cells = std::min(cells, static_cast<std::size_t>(std::floor((L - lo) / dx + 1e-9)));
  std::vector<double> x;
  const auto left = graded_run(lo, dx, growth, h_max);
  double pos = 0.0;
  x.push_back(0.0);
  for (auto it = left.rbegin(); it != left.rend(); ++it) {
    pos += *it;
    x.push_back(pos);
  }
  x.back() = lo;
  core_first = x.size() - 1;
  for (std::size_t c = 1; c <= cells; ++c) x.push_back(lo + static_cast<double>(c) * dx);
  if (L - x.back() < tol) x.back() = L;
  core_last = x.size() - 1;
  const auto right = graded_run(L - x.back(), dx, growth, h_max);
  pos = x.back();
  for (double h : right) {
    pos += h;
    x.push_back(pos);
  }
  x.back() = std::max(x.back(), L);
  if (!right.empty()) x.back() = L;
  return x;
}

bool HexMesh::in_core(std::size_t p, std::size_t margin) const {
  const auto q = ijk(p);
  for (int a = 0; a < 3; ++a) {
    const auto A = static_cast<std::size_t>(a);
    const std::size_t lo = core_lo[A] == 0 ? 0 : core_lo[A] + margin;
    const std::size_t hi = core_hi[A] + 1 == n(a) ? core_hi[A] : (core_hi[A] >= margin ? core_hi[A] - margin : 0);
    if (q[A] < lo || q[A] > hi) return false;
  }
  return true;
}

HexMesh make_graded_box(const std::array<double, 3>& size, const std::array<double, 3>& core_min,
                        const std::array<double, 3>& core_max, double dx, double growth, double h_max) {
  HexMesh m;
  m.dx = dx;
  for (std::size_t a = 0; a < 3; ++a)
    m.coord[a] = graded_axis(size[a], core_min[a], core_max[a], dx, growth, h_max, m.core_lo[a], m.core_hi[a]);
  return m;
}

}  // namespace ccmpd::mesh3d
