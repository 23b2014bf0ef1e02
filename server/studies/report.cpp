#include "studies/report.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include "studies/crack_figures.hpp"
#include "studies/sweep.hpp"

namespace ccmpd::server {

double loglog_slope(const std::vector<double>& x, const std::vector<double>& y) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (x.size() != y.size() || x.size() < 2) return nan;
  double sx = 0, sy = 0;
  const auto n = static_cast<double>(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    if (!(x[i] > 0) || !(y[i] > 0)) return nan;
    sx += std::log(x[i]);
    sy += std::log(y[i]);
  }
  const double mx = sx / n, my = sy / n;
  double sxx = 0, sxy = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double dx = std::log(x[i]) - mx, dy = std::log(y[i]) - my;
    sxx += dx * dx;
    sxy += dx * dy;
  }
  if (sxx < 1e-24) return nan;
  return sxy / sxx;
}

std::string job_ref(std::int64_t id) { return "j" + std::to_string(id); }
std::string study_ref(std::int64_t id) { return "s" + std::to_string(id); }

namespace {

bool resolution_key(const std::string& key) {
  return key == "/horizon" || key == "/m" || key == "/grid/dx" || key == "/grid/resolution";
}

double number_or_nan(const json& j, const char* key) {
  return j.contains(key) && j[key].is_number() ? j[key].get<double>() : std::numeric_limits<double>::quiet_NaN();
}

double norm(const json& v) {
  double s = 0;
  if (!v.is_array()) return std::numeric_limits<double>::quiet_NaN();
  for (const auto& x : v) s += x.get<double>() * x.get<double>();
  return std::sqrt(s);
}

std::string csv_cell(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

std::string num(const json& v) {
  if (v.is_null()) return "";
  if (v.is_number_float()) {
    std::ostringstream o;
    o.precision(10);
    o << v.get<double>();
    return o.str();
  }
  if (v.is_string()) return v.get<std::string>();
  return v.dump();
}

json value_or_null(const json& j, const char* key) { return j.is_object() && j.contains(key) ? j[key] : json(); }

std::string short_number(double v) {
  std::ostringstream o;
  o.precision(3);
  o << v;
  return o.str();
}

/// "scheme 1", "e_r target 0.01", "d2 threshold 0.001": how a point's switching reads in a legend.
std::string switching_label(const json& f) {
  const std::string scheme = f.value("scheme", "scheme1");
  if (scheme == "e_r" && f.contains("e_r_target") && f["e_r_target"].is_number())
    return "e_r target " + short_number(f["e_r_target"].get<double>());
  if (scheme == "d2" && f.contains("d2_threshold") && f["d2_threshold"].is_number())
    return "d2 threshold " + short_number(f["d2_threshold"].get<double>());
  return scheme == "scheme1" ? "scheme 1" : scheme;
}

/// A point's figures after cracking for its own typing (and the scheme 2 post-processing), from the
/// summary's e_r_after_cracking or, for a result stored before the summary had it, its history.
json after_cracking(const ResultRow& r) {
  json f = r.summary.contains("e_r_after_cracking") ? r.summary["e_r_after_cracking"] : json();
  std::string source = "summary";
  if (!f.is_object()) {
    f = crack_figures(r.result);
    source = "history";
  }
  if (!f.is_object()) return nullptr;
  const json typings = f.contains("typings") && f["typings"].is_object() ? f["typings"] : json::object();
  const std::string typing = f.value("typing", "scheme1");
  const json own = typings.contains(typing) ? typings[typing] : json::object();
  json row = {{"scheme", f.value("scheme", "scheme1")}, {"typing", typing}, {"label", switching_label(f)},
              {"from_step", value_or_null(f, "from_step")}, {"steps", value_or_null(f, "steps")},
              {"e_r_mean", value_or_null(own, "mean")}, {"e_r_max", value_or_null(own, "max")},
              {"e_r_max_step", value_or_null(own, "max_step")}, {"pd_nodes", value_or_null(own, "pd_nodes")}};
  for (const char* k : {"e_r_target", "d2_threshold", "adaptive_solves", "coupled_steps", "target_met_steps", "budget_steps"})
    if (f.contains(k)) row[k] = f[k];
  if (typing != "scheme2" && typings.contains("scheme2")) {
    const json& s2 = typings["scheme2"];
    row["scheme2"] = {{"e_r_mean", value_or_null(s2, "mean")}, {"e_r_max", value_or_null(s2, "max")},
                      {"pd_nodes", value_or_null(s2, "pd_nodes")}};
  }
  row["source"] = source;
  return row;
}

/// The trade-off of the crack points: each point's e_r after cracking against its final PD nodes and
/// wall time, and the reference points of schemes 1 and 2 (scheme 2: the post-processing typing of a
/// scheme 1 run, so it comes from that run's history and shares its wall time). Null without crack points.
json trade_off(const json& rows) {
  json points = json::array(), refs = json::array();
  int scheme1_runs = 0;
  for (const auto& row : rows)
    if (row.contains("after_cracking") && row["after_cracking"].value("scheme", "") == "scheme1") ++scheme1_runs;
  bool any = false;
  for (const auto& row : rows) {
    if (!row.contains("after_cracking")) continue;
    any = true;
    if (row["status"] != to_string(JobStatus::succeeded)) continue;
    const json& a = row["after_cracking"];
    json p = {{"point", row["point"]}, {"job", row["job"]}, {"label", a["label"]}, {"scheme", a["scheme"]},
              {"e_r_mean", a["e_r_mean"]}, {"e_r_max", a["e_r_max"]}, {"pd_nodes", a["pd_nodes"]},
              {"wall_s", value_or_null(row, "wall_s")}};
    for (const char* k : {"e_r_target", "d2_threshold", "adaptive_solves", "coupled_steps", "target_met_steps"})
      if (a.contains(k)) p[k] = a[k];
    points.push_back(p);
    if (a["scheme"] != "scheme1") continue;
    const std::string which = scheme1_runs > 1 ? " (point " + std::to_string(row["point"].get<int>()) + ")" : "";
    refs.push_back({{"label", "scheme 1" + which}, {"typing", "scheme1"}, {"point", row["point"]}, {"job", row["job"]},
                    {"e_r_mean", a["e_r_mean"]}, {"e_r_max", a["e_r_max"]}, {"pd_nodes", a["pd_nodes"]},
                    {"wall_s", value_or_null(row, "wall_s")}});
    if (a.contains("scheme2"))
      refs.push_back({{"label", "scheme 2" + which}, {"typing", "scheme2"}, {"point", row["point"]}, {"job", row["job"]},
                      {"e_r_mean", a["scheme2"]["e_r_mean"]}, {"e_r_max", a["scheme2"]["e_r_max"]},
                      {"pd_nodes", a["scheme2"]["pd_nodes"]}, {"wall_s", value_or_null(row, "wall_s")},
                      {"note", "post-processing typing of the scheme 1 run: its wall time is that run's, which solves both typings"}});
  }
  if (!any) return nullptr;
  return {{"what", "e_r of (89)/(91) after cracking (mean and max over the steps from the first broken bond on) of each "
                   "point's own typing, against its final PD nodes and its wall time; references: schemes 1 and 2 of the "
                   "scheme 1 points"},
          {"points", points},
          {"references", refs}};
}

}  // namespace

json study_report(const StudyRow& study, const std::vector<StudyPointRow>& points) {
  json report;
  report["study"] = study_ref(study.id);
  report["name"] = study_text(study.doc, "name");
  report["mode"] = study.mode;
  json keys = json::array();
  if (study.doc.contains("sweep") && study.doc["sweep"].is_object())
    for (const auto& [k, v] : study.doc["sweep"].items()) keys.push_back(k);
  report["sweep_keys"] = keys;
  std::map<std::string, int> counts;
  int dim = 0;
  json rows = json::array();
  for (const auto& p : points) {
    json row;
    row["point"] = p.point;
    row["job"] = job_ref(p.job.id);
    row["status"] = to_string(p.job.status);
    row["values"] = p.values;
    ++counts[to_string(p.job.status)];
    if (p.job.status == JobStatus::failed) row["error"] = p.job.error;
    if (p.result) {
      const json& s = p.result->summary;
      for (const char* key : {"horizon", "m", "dx", "nodes", "pd_nodes"}) row[key] = s.contains(key) ? s[key] : json();
      for (const char* key : {"e_r", "sum_F", "sum_abs_F", "F_analytical"}) row[key] = s.contains(key) ? s[key] : json();
      row["wall_s"] = p.result->stats.wall_s;
      row["cpu_s"] = p.result->stats.cpu_s;
      row["max_rss_kb"] = p.result->stats.max_rss_kb;
      if (s.contains("timings") && s["timings"].contains("total_s")) row["solver_total_s"] = s["timings"]["total_s"];
      if (s.contains("sum_F") && s["sum_F"].is_array()) dim = std::max(dim, static_cast<int>(s["sum_F"].size()));
      if (json a = after_cracking(*p.result); !a.is_null()) row["after_cracking"] = std::move(a);
    }
    rows.push_back(row);
  }
  report["points"] = rows;
  report["counts"] = counts;
  report["dim"] = dim;

  // Convergence in delta at fixed m: group succeeded points by m and by every swept value that is
  // not a resolution key; fit where a group holds at least two distinct horizons.
  std::map<std::string, std::vector<std::size_t>> groups;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const auto& row = rows[i];
    if (parse_job_status(row["status"].get<std::string>()) != JobStatus::succeeded || !row.contains("m") || !row["m"].is_number())
      continue;
    json key = json::object();
    std::ostringstream m;
    m.precision(12);
    m << row["m"].get<double>();
    key["m"] = m.str();
    for (const auto& [k, v] : row["values"].items())
      if (!resolution_key(k)) key[k] = v;
    groups[key.dump()].push_back(i);
  }
  json fits = json::array();
  for (const auto& [key, members] : groups) {
    std::vector<std::pair<double, std::size_t>> by_delta;
    std::set<double> distinct;
    for (auto i : members) {
      const double d = number_or_nan(rows[i], "horizon");
      if (std::isfinite(d)) { by_delta.push_back({d, i}); distinct.insert(d); }
    }
    if (distinct.size() < 2) continue;
    std::sort(by_delta.begin(), by_delta.end(), [](auto& a, auto& b) { return a.first > b.first; });
    std::vector<double> x, y;
    json pts = json::array(), deltas = json::array(), abs_f = json::array();
    for (const auto& [d, i] : by_delta) {
      x.push_back(d);
      y.push_back(norm(rows[i]["sum_F"]));
      pts.push_back(rows[i]["point"]);
      deltas.push_back(d);
      abs_f.push_back(y.back());
    }
    const double slope = loglog_slope(x, y);
    json fit;
    fit["fixed"] = json::parse(key);
    fit["m"] = rows[members.front()]["m"];
    fit["points"] = pts;
    fit["horizon"] = deltas;
    fit["abs_sum_F"] = abs_f;
    fit["slope"] = std::isfinite(slope) ? json(slope) : json();
    if (!std::isfinite(slope)) fit["note"] = "no fit: |sum_F| is zero at some point";
    fit["theory"] = dim == 2 ? 1 : 2;
    fit["what"] = "least-squares slope of log|sum_F| against log(delta) at fixed m";
    fits.push_back(fit);
  }
  report["convergence"] = fits;
  if (json t = trade_off(rows); !t.is_null()) report["trade_off"] = std::move(t);
  return report;
}

std::string report_csv(const json& report) {
  std::ostringstream out;
  const int dim = std::max(1, report.value("dim", 1));
  const char* axes[] = {"x", "y", "z"};
  std::vector<std::string> keys;
  for (const auto& k : report["sweep_keys"]) keys.push_back(k.get<std::string>());
  out << "point,job,status";
  for (const auto& k : keys) out << ',' << csv_cell(k);
  out << ",horizon,m,dx,nodes";
  for (const char* q : {"e_r", "sum_F", "sum_abs_F", "F_analytical"})
    for (int c = 0; c < dim; ++c) out << ',' << q << '_' << axes[c];
  out << ",wall_s,cpu_s,max_rss_kb";
  // Crack points: the switching and the figures after cracking (columns only where some point has them).
  bool crack = false;
  for (const auto& row : report["points"]) crack = crack || row.contains("after_cracking");
  static const std::pair<const char*, const char*> kCrack[] = {
      {"scheme", "switching_scheme"}, {"e_r_target", "e_r_target"}, {"d2_threshold", "d2_threshold"},
      {"from_step", "growth_start_step"}, {"steps", "steps_after_cracking"}, {"e_r_mean", "e_r_after_cracking_mean"},
      {"e_r_max", "e_r_after_cracking_max"}, {"pd_nodes", "pd_nodes_final"}, {"adaptive_solves", "adaptive_solves"},
      {"target_met_steps", "target_met_steps"}, {"coupled_steps", "coupled_steps"}};
  static const std::pair<const char*, const char*> kScheme2[] = {
      {"e_r_mean", "e_r_scheme2_mean"}, {"e_r_max", "e_r_scheme2_max"}, {"pd_nodes", "pd_nodes_scheme2"}};
  if (crack) {
    for (const auto& [key, column] : kCrack) out << ',' << column;
    for (const auto& [key, column] : kScheme2) out << ',' << column;
  }
  out << '\n';
  for (const auto& row : report["points"]) {
    out << row["point"].get<int>() << ',' << row["job"].get<std::string>() << ',' << row["status"].get<std::string>();
    for (const auto& k : keys) out << ',' << csv_cell(row["values"].contains(k) ? num(row["values"][k]) : "");
    for (const char* q : {"horizon", "m", "dx", "nodes"}) out << ',' << (row.contains(q) ? num(row[q]) : "");
    for (const char* q : {"e_r", "sum_F", "sum_abs_F", "F_analytical"})
      for (int c = 0; c < dim; ++c) {
        const bool has = row.contains(q) && row[q].is_array() && static_cast<int>(row[q].size()) > c;
        out << ',' << (has ? num(row[q][c]) : "");
      }
    for (const char* q : {"wall_s", "cpu_s", "max_rss_kb"}) out << ',' << (row.contains(q) ? num(row[q]) : "");
    if (crack) {
      const json a = row.contains("after_cracking") ? row["after_cracking"] : json::object();
      for (const auto& [key, column] : kCrack) out << ',' << csv_cell(a.contains(key) ? num(a[key]) : "");
      const json s2 = a.contains("scheme2") ? a["scheme2"] : json::object();
      for (const auto& [key, column] : kScheme2) out << ',' << (s2.contains(key) ? num(s2[key]) : "");
    }
    out << '\n';
  }
  for (const auto& fit : report["convergence"]) {
    out << "# convergence at m=" << num(fit["m"]) << ": points";
    for (const auto& p : fit["points"]) out << ' ' << p.get<int>();
    out << ", horizon";
    for (const auto& d : fit["horizon"]) out << ' ' << num(d);
    out << ", |sum_F|";
    for (const auto& f : fit["abs_sum_F"]) out << ' ' << num(f);
    out << ", fitted slope " << (fit["slope"].is_null() ? std::string("n/a") : num(fit["slope"])) << " (theory "
        << fit["theory"].get<int>() << ")\n";
  }
  if (report.contains("trade_off"))
    for (const auto& ref : report["trade_off"]["references"])
      out << "# trade-off reference " << ref["label"].get<std::string>() << ": point " << ref["point"].get<int>() << " ("
          << ref["job"].get<std::string>() << "), e_r after cracking mean " << num(ref["e_r_mean"]) << " max "
          << num(ref["e_r_max"]) << ", pd_nodes " << num(ref["pd_nodes"]) << ", wall_s " << num(ref["wall_s"]) << "\n";
  return out.str();
}

}  // namespace ccmpd::server
