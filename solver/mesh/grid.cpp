#include "mesh/grid.hpp"

namespace ccmpd {

std::vector<NodeKind> classify_box(const UniformGrid& grid, const std::vector<double>& min, const std::vector<double>& max) {
  const double tol = 1e-9 * grid.dx;
  auto inside = [&](int axis, std::size_t i) {
    const double x = grid.coord(i);
    const auto a = static_cast<std::size_t>(axis);
    return x >= min[a] - tol && x <= max[a] + tol;
  };
  std::vector<NodeKind> kind(grid.nodes(), NodeKind::fem);
  for (std::size_t k = 0; k < grid.n[2]; ++k) {
    const bool zk = grid.dim < 3 || inside(2, k);
    for (std::size_t j = 0; j < grid.n[1]; ++j) {
      const bool yj = grid.dim < 2 || inside(1, j);
      for (std::size_t i = 0; i < grid.n[0]; ++i) {
        if (zk && yj && inside(0, i)) kind[grid.index(i, j, k)] = NodeKind::pd;
      }
    }
  }
  return kind;
}

}  // namespace ccmpd
