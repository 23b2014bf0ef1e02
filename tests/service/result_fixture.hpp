#pragma once
// A small crack-run result file written by the engine's own writer (io::write_result_file): a 3 x 2
// node grid (two quadrilaterals) with snapshots at steps 0 and 2, so that the service's tests read
// the "ccmpd-result/2" layout exactly as `ccmpd run --out` writes it. The numbers are chosen so that
// a wrong row, column or step shows: coordinates (x, y) = (i, j) of node i + 3 j; damage at step 2
// is node / 10; displacement at step K is (K + node, -node, 0).
#include <string>

#include "io/result_file.hpp"
#include "spec/result.hpp"
#include "spec/spec.hpp"

namespace ccmpd::test {

inline void write_crack_result_file(const std::string& path) {
  Spec spec;
  spec.doc = {{"scene", "three_point_bending"}, {"grid", {{"size", {2.0, 1.0}}, {"dx", 1.0}}}, {"m", 3}};
  spec.scene = "three_point_bending";
  spec.dim = 2;
  spec.size = {2.0, 1.0};
  spec.dx = 1.0;
  spec.m = 3.0;
  spec.horizon = 3.0;
  Result r;
  r.scene = "three_point_bending";
  r.nodes = 6;
  r.pd_nodes = 2;
  r.horizon = 3.0;
  r.m = 3.0;
  r.dx = 1.0;
  r.sum_F = {1e-3, 2e-3};
  r.sum_abs_F = {1e-3, 4e-3};
  r.e_r = {1.0, 0.5};
  for (int j = 0; j < 2; ++j)
    for (int i = 0; i < 3; ++i) r.coordinates.insert(r.coordinates.end(), {double(i), double(j)});
  r.reactions.assign(12, 0.0);
  r.reactions[1] = 1e-3;
  r.node_kind = {0, 1, 0, 0, 1, 0};
  r.cells = {0, 1, 4, 3, 1, 2, 5, 4};
  for (int step : {0, 2}) {
    FieldSnapshot s;
    s.step = step;
    s.load = 0.5 * step;
    for (int n = 0; n < 6; ++n) {
      s.displacement.insert(s.displacement.end(), {double(step + n), double(-n)});
      s.damage.push_back(step == 2 ? n / 10.0 : 0.0);
      s.d2.push_back(n * 1e-6);
    }
    s.node_kind = {0, 1, 0, 0, 1, 0};
    s.node_kind_scheme2 = {1, 1, 1, 0, 1, 0};
    r.snapshots.push_back(s);
  }
  r.history = nlohmann::json::array();
  for (int step = 0; step < 3; ++step)
    r.history.push_back({{"step", step}, {"load", 0.5 * step}, {"e_r", {{"scheme1", 0.01 * (step + 1)}, {"scheme2", 0.001 * (3 - step)}}}});
  auto written = io::write_result_file(path, r, spec);
  if (!written) throw std::runtime_error("write_result_file: " + format_errors(written.errors()));
}

}  // namespace ccmpd::test
