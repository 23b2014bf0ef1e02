#pragma once
// The laws of the adaptive switching schemes (switching.scheme "e_r" and "d2"; section 6 of Ongaro
// et al. 2021: "the proper location and shape of the coupling interface ... can be defined by using
// an adaptive approach to convert FEM nodes into peridynamic nodes ... focused on controlling the
// out-of-balance error"). Pure functions of the current typing and fields; the crack driver
// (sequentially_linear.hpp) decides when they run and re-solves after them.
//
// Where the out-of-balance comes from. F = K u with the coupled K of system (7): PD rows hold PD
// terms, FEM rows element terms, so K is not symmetric and its columns do not sum to zero where a
// node is seen by both kinds of rows (the coupling zone, up to 2 delta either side of the
// interface). The solve makes F vanish at every free dof, so the out-of-balance of component a is
//   sum_i F_(i,a) = sum_j sum_b c^a_(j,b) u_(j,b),   c^a_k = sum_i K_(i,a),k (column sums),
// and r_j = sum_b c^a_(j,b) u_(j,b) is node j's spurious reaction: the net force of component a
// that its displacement exerts on the other nodes, zero for a node whose interactions obey action
// and reaction (a pure FEM or pure PD neighbourhood). sum_j r_j is the numerator of (89)/(91).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <vector>

#include "mesh/grid.hpp"

namespace ccmpd::fracture {

/// Spurious reaction per node, r_j = sum_b c_(dim j + b) u_(dim j + b), with c the column sums of
/// one component's rows of K (UnitOperator::column_sums) and u the solution: sum_j r_j = sum_i F_i
/// of that component (exactly, up to the free-dof residual).
inline std::vector<double> spurious_reactions(const std::vector<double>& colsum, const std::vector<double>& u, std::size_t dim) {
  const std::size_t n = u.size() / dim;
  std::vector<double> r(n, 0.0);
  for (std::size_t j = 0; j < n; ++j)
    for (std::size_t b = 0; b < dim; ++b) r[j] += colsum[dim * j + b] * u[dim * j + b];
  return r;
}

/// What one adaptive growth did: the new typing, the nodes it switched, and why it switched fewer
/// than it wanted (the PD-node budget, or no FEM node left where the law points).
struct Growth {
  std::vector<NodeKind> kind;
  std::size_t added = 0;
  bool budget = false;  // stopped by switching.max_pd_nodes
};

/// PD nodes left under the budget (max_pd_nodes; 0: no budget) for a typing with `pd` PD nodes.
inline std::size_t budget_left(std::size_t pd, long long max_pd_nodes) {
  if (max_pd_nodes <= 0) return static_cast<std::size_t>(-1);
  const auto b = static_cast<std::size_t>(max_pd_nodes);
  return pd >= b ? 0 : b - pd;
}

/// The "e_r" law, greedy: the nodes j whose spurious reaction has the sign of the out-of-balance
/// N = sum_j r_j (they make it; the others cancel part of it), in decreasing |r_j|, skipping nodes
/// with a support or the load (whose reactions are the physical ones); each switches itself and
/// its layer of neighbours (`layer(j, visit)`: the nodes one grid step away) to PD where
/// `allowed`, until `centres` nodes have switched something or the budget is spent (nodes taken
/// in that order, the last layer cut at the budget).
template <class Layer>
Growth grow_at_largest_spurious(const std::vector<NodeKind>& kind, const std::vector<double>& r, const std::vector<std::uint8_t>& constrained,
                                const std::vector<std::uint8_t>& allowed, int centres, long long max_pd_nodes, Layer&& layer) {
  Growth g{kind, 0, false};
  const std::size_t n = kind.size();
  std::size_t left = budget_left(static_cast<std::size_t>(std::count(kind.begin(), kind.end(), NodeKind::pd)), max_pd_nodes);
  const double N = std::accumulate(r.begin(), r.end(), 0.0);
  std::vector<std::size_t> order;
  for (std::size_t j = 0; j < n; ++j)
    if (constrained[j] == 0 && r[j] * N > 0.0) order.push_back(j);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    const double ra = std::fabs(r[a]), rb = std::fabs(r[b]);
    return ra != rb ? ra > rb : a < b;
  });
  int used = 0;
  for (std::size_t j : order) {
    if (used >= centres) break;
    bool any = false;
    auto take = [&](std::size_t q) {
      if (g.kind[q] != NodeKind::fem || allowed[q] == 0) return;
      if (left == 0) {
        g.budget = true;
        return;
      }
      g.kind[q] = NodeKind::pd;
      --left;
      ++g.added;
      any = true;
    };
    take(j);
    layer(j, take);
    if (any) ++used;
    if (g.budget) break;
  }
  return g;
}

/// The "d2" law: the PD region grows into the FEM nodes p (where `allowed`) with
/// lambda D2_1[p] > threshold that it reaches through `layer` (the nodes one grid step away),
/// D2_1 = D^2(u1) of (90) for the unit-load solution (D^2 is positively homogeneous: D^2(lambda u1)
/// = lambda D^2(u1)); a flood fill from the current PD nodes, largest D^2 first (what the budget
/// keeps). It moves the interface out of the zone of large second derivatives around the crack
/// (section 5.1: e_r is larger where the interface lies in larger D^2). Nodes above the threshold
/// that the region does not reach stay FEM: around the supports and the load point D^2 is large
/// too (figure 16), and PD islands there break bonds at the point constraints.
template <class Layer>
Growth grow_above_d2(const std::vector<NodeKind>& kind, const std::vector<double>& d2_unit, double lambda, double threshold,
                     const std::vector<std::uint8_t>& allowed, long long max_pd_nodes, Layer&& layer) {
  Growth g{kind, 0, false};
  const std::size_t n = kind.size();
  std::size_t left = budget_left(static_cast<std::size_t>(std::count(kind.begin(), kind.end(), NodeKind::pd)), max_pd_nodes);
  auto above = [&](std::size_t q) { return g.kind[q] == NodeKind::fem && allowed[q] != 0 && lambda * d2_unit[q] > threshold; };
  auto by_d2 = [&](std::size_t a, std::size_t b) { return d2_unit[a] != d2_unit[b] ? d2_unit[a] < d2_unit[b] : a > b; };
  std::vector<std::size_t> heap;  // the frontier: FEM nodes above the threshold next to a PD node
  std::vector<std::uint8_t> queued(n, 0);
  auto push = [&](std::size_t q) {
    if (queued[q] != 0 || !above(q)) return;
    queued[q] = 1;
    heap.push_back(q);
    std::push_heap(heap.begin(), heap.end(), by_d2);
  };
  for (std::size_t p = 0; p < n; ++p)
    if (kind[p] == NodeKind::pd) layer(p, push);
  while (!heap.empty()) {
    std::pop_heap(heap.begin(), heap.end(), by_d2);
    const std::size_t q = heap.back();
    heap.pop_back();
    if (left == 0) {
      g.budget = true;
      break;
    }
    g.kind[q] = NodeKind::pd;
    --left;
    ++g.added;
    layer(q, push);
  }
  return g;
}

}  // namespace ccmpd::fracture
