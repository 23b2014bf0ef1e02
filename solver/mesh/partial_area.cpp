#include "mesh/partial_area.hpp"

#include <algorithm>
#include <utility>
#include <cmath>

namespace ccmpd {

namespace {

// Primitive of h(x) = sqrt(R^2 - x^2) on [-R, R].
double half_chord_primitive(double R, double x) {
  const double t = std::clamp(x / R, -1.0, 1.0);
  const double h = R * std::sqrt(std::fmax(0.0, 1.0 - t * t));
  return 0.5 * (x * h + R * R * std::asin(t));
}

}  // namespace

double disk_rect_area(double R, double x0, double x1, double y0, double y1) {
  const double a = std::fmax(x0, -R), b = std::fmin(x1, R);
  if (!(b > a) || !(y1 > y0) || y0 >= R || y1 <= -R) return 0.0;
  // Break points of the integrand inside (a, b): where h(x) crosses |y0| or |y1|.
  double cuts[6];
  int n = 0;
  cuts[n++] = a;
  for (double y : {y0, y1}) {
    if (std::fabs(y) < R) {
      const double xb = std::sqrt(R * R - y * y);
      for (double c : {-xb, xb})
        if (c > a && c < b) cuts[n++] = c;
    }
  }
  cuts[n++] = b;
  for (int k = 1; k < n; ++k)  // insertion sort of at most 6 values
    for (int l = k; l > 0 && cuts[l] < cuts[l - 1]; --l) std::swap(cuts[l], cuts[l - 1]);
  double area = 0.0;
  for (int k = 0; k + 1 < n; ++k) {
    const double lo = cuts[k], hi = cuts[k + 1];
    if (!(hi > lo)) continue;
    const double xm = 0.5 * (lo + hi);
    const double hm = std::sqrt(std::fmax(0.0, R * R - xm * xm));
    // min(y1, h) = h on this piece (always so when y1 >= R: the midpoint may be the tangent point)
    const bool top_is_h = y1 >= R || hm < y1;
    const bool bottom_is_h = y0 <= -R || -hm > y0;  // max(y0, -h) = -h on this piece
    const double top = top_is_h ? hm : y1, bottom = bottom_is_h ? -hm : y0;
    if (top <= bottom) continue;  // the chord misses [y0, y1] on the whole piece
    const double H = half_chord_primitive(R, hi) - half_chord_primitive(R, lo);
    area += (top_is_h ? H : y1 * (hi - lo)) - (bottom_is_h ? -H : y0 * (hi - lo));
  }
  return area;
}

std::vector<StencilEntry> family_stencil(double delta, double dx) {
  std::vector<StencilEntry> st;
  const int reach = static_cast<int>(std::ceil(delta / dx + 0.5)) + 1;
  for (int dj = -reach; dj <= reach; ++dj)
    for (int di = -reach; di <= reach; ++di) {
      if (di == 0 && dj == 0) continue;
      const double A = cell_partial_area(delta, dx, di * dx, dj * dx);
      if (A > 0.0) st.push_back({di, dj, A});
    }
  return st;
}

}  // namespace ccmpd
