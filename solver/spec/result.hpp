#pragma once
// What a run returns. `to_json` gives the document `ccmpd run` prints (the keys of the spec contract).
#include <nlohmann/json.hpp>

#include <optional>
#include <string>
#include <cmath>
#include <vector>

#include "spec/spec.hpp"

namespace ccmpd {

/// One straight CCM-PD interface (a point in 1D, a segment in 2D).
struct InterfaceReport {
  double position = 0.0;                 // coordinate of the interface along its normal axis
  std::vector<double> normal;            // unit normal, outward from the PD region
  std::vector<double> extent;            // 2D: [from, to] along the interface
  std::optional<double> tau_num;         // 1D: (B.15)
  std::optional<double> t_num;           // 1D: (80)
  std::optional<double> F_analytical;    // 1D: this interface's term of (38)
  nlohmann::json extra = nlohmann::json::object();  // scene-specific additions
};

/// Node fields at one load step, kept for the result file (/steps/<NNNNNN>/, io/result_file.hpp); not printed.
struct FieldSnapshot {
  int step = 0;
  double load = 0.0;
  std::vector<double> displacement;  // dim values per node
  std::vector<double> damage;        // 1 - intact/initial bond area, per node
  std::vector<double> d2;            // D^2(u) (90), per node
  std::vector<int> node_kind;        // the run's typing: 0 FEM, 1 PD
  std::vector<int> node_kind_scheme2;  // the scheme 2 typing (2 delta round the broken bonds); empty where scheme 2 did not run
};

struct Timings {
  double assemble_s = 0.0;  // building the operator (or, matrix-free, evaluating K u)
  double total_s = 0.0;
  nlohmann::json more = nlohmann::json::object();  // further named phases, in seconds
};

struct Result {
  std::string scene;
  std::size_t nodes = 0;
  std::size_t pd_nodes = 0;
  double horizon = 0.0;
  double m = 0.0;
  double dx = 0.0;
  std::vector<double> sum_F;
  std::vector<double> sum_abs_F;
  std::vector<double> e_r;
  std::optional<std::vector<double>> F_analytical;
  std::optional<double> gamma;
  std::vector<InterfaceReport> interfaces;
  std::vector<std::string> warnings;
  Timings timings;
  nlohmann::json history = nlohmann::json::array();  // per-step records (crack scenes)
  nlohmann::json extra = nlohmann::json::object();   // scene-specific keys, merged at top level

  // Not printed: node data for files written with --out.
  std::vector<double> coordinates;  // dim values per node
  std::vector<double> reactions;    // dim values per node, F = K u
  std::vector<double> node_out_of_balance;  // dim values per node: share of sum F (plate2d); may be empty
  std::vector<int> node_kind;       // 0 FEM, 1 PD
  std::vector<FieldSnapshot> snapshots;  // per-step node fields for the result file (crack scenes)
  std::vector<long long> cells;          // node indices per cell for the result file: 4 per quad (2D), 8 per hexahedron (3D, VTK order); may be empty
};

/// The result document: the contract's keys plus the resolved spec, its SHA-256 and the code version.
nlohmann::json to_json(const Result& result, const Spec& spec);

/// e_r = |sum F| / sum |F| per component (79), (86); 0 where every F vanishes.
std::vector<double> out_of_balance(const std::vector<double>& sum_F, const std::vector<double>& sum_abs_F);

/// e_r = |sum F_i| / sum |F_i| of one set of reactions: (79), (86) per component, and (89) / (91)
/// over the vertical support reactions of the crack scenes (0 when every F_i is 0).
inline double out_of_balance_ratio(double sum_F, double sum_abs_F) { return sum_abs_F > 0 ? std::fabs(sum_F) / sum_abs_F : 0.0; }
double out_of_balance(const std::vector<double>& reactions);

/// Fills sum_F, sum_abs_F and e_r from the per-node reactions (dim values per node).
void summarise_reactions(Result& result, int dim);

/// True when every number in the document is finite (no NaN or inf may reach a result).
bool all_finite(const nlohmann::json& doc);

}  // namespace ccmpd
