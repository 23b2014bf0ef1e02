#include "spec/result.hpp"

#include <cmath>

namespace ccmpd {

using nlohmann::json;

std::vector<double> out_of_balance(const std::vector<double>& sum_F, const std::vector<double>& sum_abs_F) {
  std::vector<double> e(sum_F.size(), 0.0);
  for (std::size_t k = 0; k < sum_F.size(); ++k) e[k] = out_of_balance_ratio(sum_F[k], sum_abs_F[k]);
  return e;
}

double out_of_balance(const std::vector<double>& reactions) {
  double sum = 0.0, sum_abs = 0.0;
  for (double F : reactions) {
    sum += F;
    sum_abs += std::fabs(F);
  }
  return out_of_balance_ratio(sum, sum_abs);
}

void summarise_reactions(Result& result, int dim) {
  const auto d = static_cast<std::size_t>(dim);
  result.sum_F.assign(d, 0.0);
  result.sum_abs_F.assign(d, 0.0);
  // Compensated (Kahan-Neumaier) sums: sum F is a small difference of large terms.
  std::vector<double> comp(d, 0.0);
  for (std::size_t i = 0; i < result.reactions.size(); ++i) {
    const std::size_t k = i % d;
    const double v = result.reactions[i];
    const double t = result.sum_F[k] + v;
    comp[k] += std::fabs(result.sum_F[k]) >= std::fabs(v) ? (result.sum_F[k] - t) + v : (v - t) + result.sum_F[k];
    result.sum_F[k] = t;
    result.sum_abs_F[k] += std::fabs(v);
  }
  for (std::size_t k = 0; k < d; ++k) result.sum_F[k] += comp[k];
  result.e_r = out_of_balance(result.sum_F, result.sum_abs_F);
}

bool all_finite(const json& doc) {
  if (doc.is_number_float()) return std::isfinite(doc.get<double>());
  if (doc.is_object() || doc.is_array()) {
    for (const auto& v : doc) if (!all_finite(v)) return false;
  }
  return true;
}

json to_json(const Result& r, const Spec& spec) {
  json j;
  j["scene"] = r.scene;
  j["nodes"] = r.nodes;
  j["pd_nodes"] = r.pd_nodes;
  j["horizon"] = r.horizon;
  j["m"] = r.m;
  j["dx"] = r.dx;
  j["sum_F"] = r.sum_F;
  j["sum_abs_F"] = r.sum_abs_F;
  j["e_r"] = r.e_r;
  if (r.F_analytical) j["F_analytical"] = *r.F_analytical;
  if (r.gamma) j["gamma"] = *r.gamma;
  json itfs = json::array();
  for (const auto& itf : r.interfaces) {
    json e;
    e["position"] = itf.position;
    e["normal"] = itf.normal;
    if (!itf.extent.empty()) e["extent"] = itf.extent;
    if (itf.tau_num) e["tau_num"] = *itf.tau_num;
    if (itf.t_num) e["t_num"] = *itf.t_num;
    if (itf.F_analytical) e["F_analytical"] = *itf.F_analytical;
    for (const auto& [k, v] : itf.extra.items()) e[k] = v;
    itfs.push_back(e);
  }
  j["interfaces"] = itfs;
  j["warnings"] = r.warnings;
  json t = r.timings.more;
  t["assemble_s"] = r.timings.assemble_s;
  t["total_s"] = r.timings.total_s;
  j["timings"] = t;
  if (!r.history.empty()) j["history"] = r.history;
  for (const auto& [k, v] : r.extra.items()) j[k] = v;
  j["spec"] = spec.doc;
  j["spec_sha256"] = spec_hash(spec);
  j["code_version"] = code_version();
  return j;
}

}  // namespace ccmpd
