#pragma once
// Exact area of a disk intersected with an axis-aligned rectangle (the 2D "partial volume" of a
// family node: its square cell cut by the horizon disk of node i), Seleson 2014 style: the chord
// length of the disk is integrated analytically between its break points.
#include <vector>

namespace ccmpd {

/// Area of { (x, y) : x^2 + y^2 <= R^2 } intersected with [x0, x1] x [y0, y1] (disk centred at the
/// origin). A = integral over x of max(0, min(y1, h(x)) - max(y0, -h(x))), h(x) = sqrt(R^2 - x^2);
/// between break points (x = +-R, h(x) = |y0|, h(x) = |y1|) each bound is a constant or +-h, and
/// integral h dx = (x h(x) + R^2 asin(x/R)) / 2. Exact to rounding; 0 when the sets do not meet.
double disk_rect_area(double R, double x0, double x1, double y0, double y1);

/// Partial area A_j^(i) of the square cell (edge dx) of the node at offset (ox, oy) from the centre
/// of a disk of radius delta (the family is every node whose cell meets the disk).
inline double cell_partial_area(double delta, double dx, double ox, double oy) {
  return disk_rect_area(delta, ox - 0.5 * dx, ox + 0.5 * dx, oy - 0.5 * dx, oy + 0.5 * dx);
}

/// One entry of the (translation-invariant) family stencil of a node in the bulk.
struct StencilEntry {
  int di = 0, dj = 0;   // lattice offset of the family node
  double area = 0.0;    // A_j^(i), exact partial area of its cell
};

/// The family stencil on a square lattice of spacing dx: every offset (di, dj) != (0, 0) whose
/// cell meets the disk of radius delta, with its partial area. Ordered by (dj, di).
std::vector<StencilEntry> family_stencil(double delta, double dx);

}  // namespace ccmpd
