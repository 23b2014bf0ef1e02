#pragma once
// The CSV exports of the node arrays (`ccmpd export DIR/result.h5 --csv OUT`, `ccmpd run --csv`):
// the columns `ccmpd run --out` wrote before the result file (issue 15), which users and tests parse.
//   reactions.csv       node, x[, y[, z]], kind (FEM | PD), F (1D) | F_x, F_y[, F_z]
//   out_of_balance.csv  node, x[, y], kind, B_x[, B_y]: only the nodes with a non-zero share of sum F
// Numbers are the shortest text that reads back as the same double (std::to_chars), written into
// one buffer sized up front: 1.49 M nodes take ~0.1 s instead of the ~2 s of an ostringstream.
#include <cstddef>
#include <string>
#include <vector>

namespace ccmpd::io {

/// coordinates and reactions: dim values per node; kind: 0 FEM, 1 PD (kind.size() nodes).
std::string reactions_csv(const std::vector<double>& coordinates, const std::vector<int>& kind, const std::vector<double>& reactions, int dim);

/// The rows of the nodes whose share b_i of sum F is non-zero in some component.
std::string out_of_balance_csv(const std::vector<double>& coordinates, const std::vector<int>& kind, const std::vector<double>& out_of_balance,
                               int dim);

}  // namespace ccmpd::io
