#include "studies/report.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <sstream>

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
  out << ",wall_s,cpu_s,max_rss_kb\n";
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
  return out.str();
}

}  // namespace ccmpd::server
