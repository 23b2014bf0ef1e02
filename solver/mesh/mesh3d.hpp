#pragma once
// Structured hexahedral meshes for the 3D scenes: the tensor product of three node
// coordinate lists. Each axis has a uniform core (spacing dx) and, outside it, spacings that grow
// geometrically (ratio `growth`, capped at `h_max`) towards the ends, scaled so that the last node
// lands exactly on the end. The PD zone and its switching stay inside the core, where the mesh
// is the uniform grid the meshfree PD discretization needs.
#include <array>
#include <cstddef>
#include <vector>

namespace ccmpd::mesh3d {

/// Node coordinates of one axis over [0, L]: uniform with spacing dx on [core_min, core_max]
/// (core_min snapped down and core_max up to whole multiples of dx from core_min, both clipped to
/// [0, L]), graded outside. `core_first`/`core_last` receive the node indices of the core ends.
std::vector<double> graded_axis(double L, double core_min, double core_max, double dx, double growth, double h_max,
                                std::size_t& core_first, std::size_t& core_last);

struct HexMesh {
  std::array<std::vector<double>, 3> coord;     // node coordinates per axis
  std::array<std::size_t, 3> core_lo{}, core_hi{};  // node index range of the uniform core per axis
  double dx = 0.0;                              // core spacing

  std::size_t n(int a) const { return coord[static_cast<std::size_t>(a)].size(); }
  std::size_t nodes() const { return n(0) * n(1) * n(2); }
  std::size_t cells() const { return (n(0) - 1) * (n(1) - 1) * (n(2) - 1); }
  /// Linear node index; axis 0 runs fastest.
  std::size_t index(std::size_t i, std::size_t j, std::size_t k) const { return i + n(0) * (j + n(1) * k); }
  std::array<std::size_t, 3> ijk(std::size_t p) const { return {p % n(0), (p / n(0)) % n(1), p / (n(0) * n(1))}; }
  std::size_t cell_index(std::size_t i, std::size_t j, std::size_t k) const { return i + (n(0) - 1) * (j + (n(1) - 1) * k); }
  std::array<std::size_t, 3> cell_ijk(std::size_t c) const {
    return {c % (n(0) - 1), (c / (n(0) - 1)) % (n(1) - 1), c / ((n(0) - 1) * (n(1) - 1))};
  }
  std::array<double, 3> x(std::size_t p) const {
    const auto q = ijk(p);
    return {coord[0][q[0]], coord[1][q[1]], coord[2][q[2]]};
  }
  /// Is node p inside the uniform core, at least `margin` node layers from its faces along the axes
  /// where the core ends inside the body (a core face on the body's surface needs no margin)?
  bool in_core(std::size_t p, std::size_t margin = 0) const;
};

/// Mesh of the box [0, size] with the uniform core [core_min, core_max].
HexMesh make_graded_box(const std::array<double, 3>& size, const std::array<double, 3>& core_min,
                        const std::array<double, 3>& core_max, double dx, double growth, double h_max);

}  // namespace ccmpd::mesh3d
