#include "studies/crack_figures.hpp"

#include <cmath>
#include <map>
#include <string>

namespace ccmpd::server {

std::string run_typing_key(const std::string& scheme) {
  if (scheme == "e_r") return "adaptive";
  if (scheme == "d2") return "d2";
  return "scheme1";
}

namespace {

bool has_er_object(const json& h) { return h.is_object() && h.contains("e_r") && h["e_r"].is_object(); }

int step_of(const json& h, int fallback) {
  return h.contains("step") && h["step"].is_number_integer() ? h["step"].get<int>() : fallback;
}

}  // namespace

json crack_figures(const json& result) {
  if (!result.is_object() || !result.contains("history") || !result["history"].is_array()) return nullptr;
  const json& history = result["history"];
  bool any = false;
  for (const auto& h : history) any = any || has_er_object(h);
  if (!any) return nullptr;

  json out = json::object();
  const json sw = result.contains("switching") && result["switching"].is_object() ? result["switching"] : json::object();
  const std::string scheme = sw.contains("scheme") && sw["scheme"].is_string() ? sw["scheme"].get<std::string>() : "scheme1";
  const std::string run = run_typing_key(scheme);
  out["scheme"] = scheme;
  out["typing"] = run;
  for (const char* k : {"e_r_target", "d2_threshold", "adaptive_solves", "coupled_steps", "target_met_steps", "budget_steps"})
    if (sw.contains(k)) out[k] = sw[k];

  // The first broken bond: the driver's growth_start_step, or (results written before it) the first
  // record whose broken_bonds count is positive.
  json from = nullptr;
  if (result.contains("growth_start_step") && result["growth_start_step"].is_number_integer()) {
    from = result["growth_start_step"];
  } else if (!result.contains("growth_start_step")) {
    for (std::size_t i = 0; i < history.size(); ++i) {
      const json& h = history[i];
      if (h.is_object() && h.contains("broken_bonds") && h["broken_bonds"].is_number() && h["broken_bonds"].get<double>() > 0) {
        from = step_of(h, static_cast<int>(i) + 1);
        break;
      }
    }
  }
  out["from_step"] = from;

  struct Acc {
    double sum = 0, max = -1;
    int n = 0, max_step = 0;
    json pd_nodes;
  };
  std::map<std::string, Acc> acc;
  int steps = 0;
  for (std::size_t i = 0; i < history.size(); ++i) {
    const json& h = history[i];
    if (!has_er_object(h)) continue;
    const int step = step_of(h, static_cast<int>(i) + 1);
    const bool after = !from.is_null() && step >= from.get<int>();
    if (after) ++steps;
    for (const auto& [typing, v] : h["e_r"].items()) {
      Acc& a = acc[typing];
      const std::string count_key = typing == run ? "pd_nodes" : "pd_nodes_" + typing;
      if (h.contains(count_key) && h[count_key].is_number()) a.pd_nodes = h[count_key];
      if (!after || !v.is_number()) continue;
      const double e = v.get<double>();
      if (!std::isfinite(e)) continue;
      a.sum += e;
      ++a.n;
      if (e > a.max) {
        a.max = e;
        a.max_step = step;
      }
    }
  }
  out["steps"] = steps;
  json typings = json::object();
  for (const auto& [typing, a] : acc) {
    json t;
    t["mean"] = a.n > 0 ? json(a.sum / a.n) : json();
    t["max"] = a.n > 0 ? json(a.max) : json();
    t["max_step"] = a.n > 0 ? json(a.max_step) : json();
    t["steps"] = a.n;
    t["pd_nodes"] = a.pd_nodes;
    typings[typing] = std::move(t);
  }
  out["typings"] = std::move(typings);
  return out;
}

}  // namespace ccmpd::server
