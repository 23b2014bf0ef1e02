#pragma once
// Uniform grids: nodes at i*dx along each axis, i = 0 ... floor(L/dx + 1e-9) (the spec contract, `grid.dx`).
#include <array>
#include <cmath>
#include <cstddef>
#include <vector>

namespace ccmpd {

enum class NodeKind : int { fem = 0, pd = 1 };

struct UniformGrid {
  int dim = 1;
  double dx = 1.0;
  std::array<std::size_t, 3> n{1, 1, 1};  // nodes per axis

  static UniformGrid make(int dim, const std::vector<double>& size, double dx) {
    UniformGrid g;
    g.dim = dim;
    g.dx = dx;
    for (int k = 0; k < dim; ++k) g.n[static_cast<std::size_t>(k)] = static_cast<std::size_t>(std::floor(size[static_cast<std::size_t>(k)] / dx + 1e-9)) + 1;
    return g;
  }
  std::size_t nodes() const { return n[0] * n[1] * n[2]; }
  /// Linear index of (i, j, k); axis 0 runs fastest.
  std::size_t index(std::size_t i, std::size_t j = 0, std::size_t k = 0) const { return i + n[0] * (j + n[1] * k); }
  double coord(std::size_t i) const { return static_cast<double>(i) * dx; }
};

/// Nodes whose coordinates lie in [min, max] on every axis (tolerance 1e-9 dx) are PD, others FEM.
std::vector<NodeKind> classify_box(const UniformGrid& grid, const std::vector<double>& min, const std::vector<double>& max);

}  // namespace ccmpd
