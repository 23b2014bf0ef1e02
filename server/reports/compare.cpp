#include "reports/compare.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <sstream>

#include "core/json_pointer.hpp"
#include "studies/report.hpp"
#include "studies/sweep.hpp"

namespace ccmpd::server {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

Error invalid(std::string pointer, std::string reason) { return Error{std::move(pointer), std::move(reason), ErrorKind::invalid_spec}; }

double as_number(const json& v) { return v.is_number() ? v.get<double>() : kNaN; }

json number_json(double v) { return std::isfinite(v) ? json(v) : json(); }

/// Numeric leaves of a record, keys joined by '.', array elements by index.
void flatten(const json& v, const std::string& prefix, std::map<std::string, double>& out) {
  if (v.is_number()) out[prefix] = v.get<double>();
  else if (v.is_object())
    for (const auto& [k, x] : v.items()) flatten(x, prefix.empty() ? k : prefix + "." + k, out);
  else if (v.is_array())
    for (std::size_t i = 0; i < v.size(); ++i) flatten(v[i], prefix + "." + std::to_string(i), out);
}

bool parse_tolerance(const json& doc, const std::string& pointer, Tolerance& t, std::vector<Error>& errors) {
  if (!doc.is_object()) {
    errors.push_back(invalid(pointer, "must be an object {\"rtol\", \"atol\"}"));
    return false;
  }
  for (const auto& [k, v] : doc.items()) {
    if (k != "rtol" && k != "atol") {
      errors.push_back(invalid(pointer + "/" + escape_pointer_token(k), "unknown key (allowed: rtol, atol)"));
      continue;
    }
    if (!v.is_number() || !(v.get<double>() >= 0) || !std::isfinite(v.get<double>())) {
      errors.push_back(invalid(pointer + "/" + k, "must be a finite number >= 0"));
      continue;
    }
    (k == "rtol" ? t.rtol : t.atol) = v.get<double>();
  }
  return true;
}

std::string point_label(const json& values) {
  if (!values.is_object() || values.empty()) return "(base)";
  std::string out;
  for (const auto& [k, v] : values.items()) {
    std::string text = v.is_string() ? v.get<std::string>() : v.dump();
    if (text.size() > 40) text = text.substr(0, 37) + "...";
    out += (out.empty() ? "" : ", ") + k + "=" + text;
  }
  return out;
}

struct Check {
  bool ok = true;
  double diff = 0, allowed = 0;
};

Check check(double a, double b, const Tolerance& t) {
  Check c;
  c.ok = within(a, b, t);
  c.diff = std::fabs(a - b);
  c.allowed = t.atol + t.rtol * std::fabs(b);
  return c;
}

}  // namespace

Tolerance Tolerances::lookup(const std::string& metric) const {
  std::string key = metric;
  while (true) {
    if (auto it = metrics.find(key); it != metrics.end()) return it->second;
    const auto dot = key.rfind('.');
    if (dot == std::string::npos) return fallback;
    key.erase(dot);
  }
}

json Tolerances::to_json() const {
  json m = json::object();
  for (const auto& [k, t] : metrics) m[k] = {{"rtol", t.rtol}, {"atol", t.atol}};
  return {{"default", {{"rtol", fallback.rtol}, {"atol", fallback.atol}}},
          {"metrics", m},
          {"run_time", {{"max_ratio", run_time.max_ratio}, {"min_seconds", run_time.min_seconds}}}};
}

Outcome<Tolerances> parse_tolerances(const json& doc) {
  Tolerances t;
  std::vector<Error> errors;
  if (doc.is_null()) return t;
  if (!doc.is_object()) return invalid("", "tolerances must be an object with default, metrics, run_time");
  for (const auto& [k, v] : doc.items()) {
    if (k == "default") parse_tolerance(v, "/default", t.fallback, errors);
    else if (k == "metrics") {
      if (!v.is_object()) {
        errors.push_back(invalid("/metrics", "must be an object of metric name -> {rtol, atol}"));
        continue;
      }
      for (const auto& [name, tv] : v.items()) {
        Tolerance mt = t.fallback;
        // Unspecified fields of a metric take the default's (parsed first when it precedes).
        if (doc.contains("default") && doc["default"].is_object()) {
          std::vector<Error> ignored;
          parse_tolerance(doc["default"], "/default", mt, ignored);
        }
        if (parse_tolerance(tv, "/metrics/" + escape_pointer_token(name), mt, errors)) t.metrics[name] = mt;
      }
    } else if (k == "run_time") {
      if (!v.is_object()) {
        errors.push_back(invalid("/run_time", "must be an object {\"max_ratio\", \"min_seconds\"}"));
        continue;
      }
      for (const auto& [rk, rv] : v.items()) {
        const bool known = rk == "max_ratio" || rk == "min_seconds";
        if (!known) errors.push_back(invalid("/run_time/" + escape_pointer_token(rk), "unknown key (allowed: max_ratio, min_seconds)"));
        else if (!rv.is_number() || !std::isfinite(rv.get<double>()) || rv.get<double>() < 0 ||
                 (rk == "max_ratio" && rv.get<double>() < 1.0))
          errors.push_back(invalid("/run_time/" + rk, rk == "max_ratio" ? "must be a number >= 1" : "must be a number >= 0"));
        else (rk == "max_ratio" ? t.run_time.max_ratio : t.run_time.min_seconds) = rv.get<double>();
      }
    } else if (k != "description") {
      errors.push_back(invalid("/" + escape_pointer_token(k), "unknown key (allowed: default, metrics, run_time, description)"));
    }
  }
  if (!errors.empty()) return errors;
  return t;
}

bool within(double candidate, double baseline, const Tolerance& t) {
  const bool na = std::isnan(candidate), nb = std::isnan(baseline);
  if (na || nb) return na && nb;
  if (std::isinf(candidate) || std::isinf(baseline)) return candidate == baseline;
  return std::fabs(candidate - baseline) <= t.atol + t.rtol * std::fabs(baseline);
}

json study_snapshot(const StudyRow& study, const std::vector<StudyPointRow>& points) {
  json snap;
  snap["study"] = study_ref(study.id);
  snap["name"] = study_text(study.doc, "name", study_ref(study.id));
  snap["mode"] = study.mode;
  snap["hash"] = study.hash;
  std::set<std::string> versions;
  json list = json::array();
  for (const auto& p : points) {
    json v;
    v["point"] = p.point;
    v["values"] = p.values;
    v["job"] = job_ref(p.job.id);
    v["status"] = to_string(p.job.status);
    v["scene"] = p.job.scene;
    v["spec_sha256"] = p.job.spec_hash;
    if (!p.job.error.empty()) v["error"] = p.job.error;
    if (p.result) {
      const json& s = p.result->summary;
      const json& r = p.result->result;
      for (const char* key : {"e_r", "sum_F", "sum_abs_F", "nodes", "pd_nodes"})
        if (s.contains(key)) v[key] = s[key];
      if (r.is_object() && r.contains("code_version")) {
        v["code_version"] = r["code_version"];
        versions.insert(r["code_version"].get<std::string>());
      }
      v["wall_s"] = p.result->stats.wall_s;
      v["cpu_s"] = p.result->stats.cpu_s;
      v["max_rss_kb"] = p.result->stats.max_rss_kb;
      if (r.is_object() && r.contains("history") && r["history"].is_array() && !r["history"].empty())
        v["history"] = r["history"];
    }
    list.push_back(v);
  }
  snap["code_versions"] = json(std::vector<std::string>(versions.begin(), versions.end()));
  snap["points"] = list;
  return snap;
}

json snapshot_document(const std::vector<json>& studies) {
  json doc = {{"format", "ccmpd-snapshot/1"}, {"studies", json::array()}};
  std::set<std::string> versions;
  for (const auto& s : studies) {
    doc["studies"].push_back(s);
    for (const auto& v : s.value("code_versions", json::array())) versions.insert(v.get<std::string>());
  }
  doc["code_versions"] = json(std::vector<std::string>(versions.begin(), versions.end()));
  return doc;
}

std::vector<Error> snapshot_complete(const json& snapshot) {
  std::vector<Error> errors;
  if (!snapshot.is_object() || !snapshot.contains("studies") || !snapshot["studies"].is_array())
    return {invalid("/studies", "not a snapshot document")};
  const auto& studies = snapshot["studies"];
  for (std::size_t i = 0; i < studies.size(); ++i) {
    const auto& pts = studies[i].value("points", json::array());
    if (pts.empty()) errors.push_back(invalid("/studies/" + std::to_string(i), "the study has no points"));
    for (std::size_t k = 0; k < pts.size(); ++k) {
      const std::string status = pts[k].value("status", "");
      if (parse_job_status(status) != JobStatus::succeeded)
        errors.push_back(Error{"/studies/" + std::to_string(i) + "/points/" + std::to_string(k),
                               "study " + studies[i].value("study", std::string("?")) + " point " + std::to_string(k) +
                                   " is " + status + " (a baseline needs every point succeeded)",
                               ErrorKind::resource});
    }
  }
  return errors;
}

json compare_snapshots(const json& baseline, const json& candidate, const Tolerances& tol) {
  json out;
  out["format"] = "ccmpd-comparison/1";
  out["baseline"] = {{"name", baseline.value("name", "")}, {"code_versions", baseline.value("code_versions", json::array())},
                     {"studies", json::array()}};
  out["candidate"] = {{"name", candidate.value("name", "")}, {"code_versions", candidate.value("code_versions", json::array())},
                      {"studies", json::array()}};
  out["tolerances"] = tol.to_json();
  json accuracy = json::array(), slow = json::array(), studies_out = json::array();
  int checked = 0, failed_metrics = 0, points_total = 0, points_failed = 0;

  const json bstudies = baseline.value("studies", json::array());
  const json cstudies = candidate.value("studies", json::array());
  for (const auto& s : bstudies) out["baseline"]["studies"].push_back(s.value("study", ""));
  for (const auto& s : cstudies) out["candidate"]["studies"].push_back(s.value("study", ""));
  std::set<std::size_t> used_studies;

  for (const auto& bs : bstudies) {
    const std::string name = bs.value("name", "");
    std::size_t ci = cstudies.size();
    for (std::size_t i = 0; i < cstudies.size(); ++i)
      if (!used_studies.count(i) && cstudies[i].value("name", "") == name) { ci = i; break; }
    // One study on each side: compare them whatever their names.
    if (ci == cstudies.size() && bstudies.size() == 1 && cstudies.size() == 1) ci = 0;
    json so = {{"name", name}, {"baseline_study", bs.value("study", "")}, {"points", json::array()}, {"new_points", json::array()}};
    if (ci == cstudies.size()) {
      so["candidate_study"] = nullptr;
      so["verdict"] = "accuracy_regression";
      accuracy.push_back({{"study", name}, {"metric", "study"}, {"reason", "the candidate has no study named " + name}});
      studies_out.push_back(so);
      continue;
    }
    used_studies.insert(ci);
    const json& cs = cstudies[ci];
    so["candidate_study"] = cs.value("study", "");
    const json bpts = bs.value("points", json::array());
    const json cpts = cs.value("points", json::array());
    std::set<std::size_t> used_points;
    bool study_ok = true;
    for (const auto& bp : bpts) {
      ++points_total;
      json po = {{"point", bp.value("point", 0)}, {"values", bp.value("values", json::object())},
                 {"label", point_label(bp.value("values", json::object()))}, {"metrics", json::array()},
                 {"history", json::array()}};
      po["baseline_job"] = bp.value("job", "");
      auto regress = [&](json entry) {
        entry["study"] = name;
        entry["point"] = po["point"];
        entry["label"] = po["label"];
        accuracy.push_back(std::move(entry));
      };
      std::size_t k = cpts.size();
      for (std::size_t i = 0; i < cpts.size(); ++i)
        if (!used_points.count(i) && cpts[i].value("values", json::object()) == bp.value("values", json::object())) { k = i; break; }
      bool point_ok = true;
      if (k == cpts.size()) {
        po["status"] = "missing";
        regress({{"metric", "point"}, {"reason", "the candidate has no point with these values"}});
        point_ok = false;
      } else {
        used_points.insert(k);
        const json& cp = cpts[k];
        po["candidate_job"] = cp.value("job", "");
        po["status"] = cp.value("status", "");
        po["spec_changed"] = cp.value("spec_sha256", "") != bp.value("spec_sha256", "");
        po["baseline_code_version"] = bp.value("code_version", "");
        po["candidate_code_version"] = cp.value("code_version", "");
        if (parse_job_status(po["status"].get<std::string>()) != JobStatus::succeeded) {
          regress({{"metric", "status"}, {"baseline", bp.value("status", "")}, {"candidate", po["status"]},
                   {"reason", "the candidate point is " + po["status"].get<std::string>() +
                                  (cp.contains("error") ? ": " + cp["error"].get<std::string>() : std::string())}});
          point_ok = false;
        } else {
          for (const char* key : {"e_r", "sum_F"}) {
            const json bv = bp.value(key, json::array()), cv = cp.value(key, json::array());
            if (bv.size() != cv.size()) {
              regress({{"metric", key}, {"reason", "component counts differ: " + std::to_string(bv.size()) + " vs " +
                                                       std::to_string(cv.size())}});
              point_ok = false;
              continue;
            }
            for (std::size_t c = 0; c < bv.size(); ++c) {
              const std::string metric = std::string(key) + "." + std::to_string(c);
              const Tolerance t = tol.lookup(metric);
              const double b = as_number(bv[c]), a = as_number(cv[c]);
              const Check r = check(a, b, t);
              ++checked;
              json m = {{"metric", metric}, {"baseline", number_json(b)}, {"candidate", number_json(a)},
                        {"abs_diff", number_json(r.diff)}, {"allowed", r.allowed}, {"rtol", t.rtol}, {"atol", t.atol},
                        {"ok", r.ok}};
              po["metrics"].push_back(m);
              if (!r.ok) {
                ++failed_metrics;
                point_ok = false;
                regress(m);
              }
            }
          }
          // Per-step history (crack scenes): every numeric key of every step.
          const json bh = bp.value("history", json::array()), ch = cp.value("history", json::array());
          if (!bh.empty() || !ch.empty()) {
            if (bh.size() != ch.size()) {
              ++checked;
              ++failed_metrics;
              point_ok = false;
              json m = {{"metric", "history.steps"}, {"baseline", bh.size()}, {"candidate", ch.size()}, {"ok", false},
                        {"reason", "step counts differ"}};
              po["metrics"].push_back(m);
              regress(m);
            }
            const std::size_t steps = std::min(bh.size(), ch.size());
            std::vector<std::map<std::string, double>> fb(steps), fc(steps);
            std::set<std::string> keys;
            for (std::size_t i = 0; i < steps; ++i) {
              flatten(bh[i], "", fb[i]);
              flatten(ch[i], "", fc[i]);
              for (const auto& [kname, x] : fb[i]) keys.insert(kname);
            }
            for (const auto& key : keys) {
              const std::string metric = "history." + key;
              const Tolerance t = tol.lookup(metric);
              json hb = json::array(), hc = json::array();
              bool ok = true;
              double worst = -1.0;
              std::size_t worst_step = 0;
              int bad_steps = 0;
              for (std::size_t i = 0; i < steps; ++i) {
                const double b = fb[i].count(key) ? fb[i][key] : kNaN;
                const double a = fc[i].count(key) ? fc[i][key] : kNaN;
                hb.push_back(number_json(b));
                hc.push_back(number_json(a));
                const Check r = check(a, b, t);
                // How far out (diff / allowed): the worst step is the one furthest from its baseline.
                double score = r.allowed > 0 ? r.diff / r.allowed : (r.diff > 0 ? 1e300 : 0.0);
                if (!r.ok && !(score > 1.0)) score = 1e300;  // NaN against a number
                if (!r.ok) { ok = false; ++bad_steps; }
                if (score > worst) { worst = score; worst_step = i; }
              }
              ++checked;
              json m = {{"metric", metric}, {"steps", steps}, {"rtol", t.rtol}, {"atol", t.atol}, {"ok", ok},
                        {"failed_steps", bad_steps}, {"worst_step", worst_step}, {"baseline", hb}, {"candidate", hc}};
              if (steps > 0) {
                const double b = as_number(hb[worst_step]), a = as_number(hc[worst_step]);
                m["worst"] = {{"step", worst_step}, {"baseline", number_json(b)}, {"candidate", number_json(a)},
                              {"abs_diff", number_json(std::fabs(a - b))}, {"allowed", t.atol + t.rtol * std::fabs(b)}};
              }
              po["history"].push_back(m);
              if (!ok) {
                ++failed_metrics;
                point_ok = false;
                regress({{"metric", metric}, {"step", worst_step}, {"failed_steps", bad_steps},
                         {"baseline", m["worst"]["baseline"]}, {"candidate", m["worst"]["candidate"]},
                         {"abs_diff", m["worst"]["abs_diff"]}, {"allowed", m["worst"]["allowed"]}});
              }
            }
          }
          // Run time: reported apart; never an accuracy regression.
          const double bw = as_number(bp.value("wall_s", json())), cw = as_number(cp.value("wall_s", json()));
          json rt = {{"baseline_s", number_json(bw)}, {"candidate_s", number_json(cw)}, {"max_ratio", tol.run_time.max_ratio},
                     {"min_seconds", tol.run_time.min_seconds}};
          const double ratio = bw > 0 ? cw / bw : kNaN;
          rt["ratio"] = number_json(ratio);
          const bool timed = std::isfinite(ratio) && std::max(bw, cw) >= tol.run_time.min_seconds;
          rt["timed"] = timed;
          rt["regression"] = timed && ratio > tol.run_time.max_ratio;
          po["run_time"] = rt;
          if (rt["regression"].get<bool>())
            slow.push_back({{"study", name}, {"point", po["point"]}, {"label", po["label"]}, {"baseline_s", bw},
                            {"candidate_s", cw}, {"ratio", ratio}, {"max_ratio", tol.run_time.max_ratio}});
        }
      }
      po["verdict"] = point_ok ? "pass" : "accuracy_regression";
      if (!point_ok) { ++points_failed; study_ok = false; }
      so["points"].push_back(po);
    }
    for (std::size_t i = 0; i < cpts.size(); ++i)
      if (!used_points.count(i))
        so["new_points"].push_back({{"point", cpts[i].value("point", 0)}, {"values", cpts[i].value("values", json::object())}});
    so["verdict"] = study_ok ? "pass" : "accuracy_regression";
    studies_out.push_back(so);
  }
  json extra = json::array();
  for (std::size_t i = 0; i < cstudies.size(); ++i)
    if (!used_studies.count(i)) extra.push_back(cstudies[i].value("name", ""));
  out["new_studies"] = extra;
  out["studies"] = studies_out;
  out["accuracy_regressions"] = accuracy;
  out["run_time_regressions"] = slow;
  out["verdict"] = accuracy.empty() ? "pass" : "accuracy_regression";
  out["run_time_verdict"] = slow.empty() ? "pass" : "run_time_regression";
  out["counts"] = {{"points", points_total}, {"points_with_accuracy_regression", points_failed},
                   {"metrics_checked", checked}, {"metrics_failed", failed_metrics},
                   {"accuracy_regressions", accuracy.size()}, {"run_time_regressions", slow.size()}};
  return out;
}

int comparison_exit_code(const json& comparison, bool fail_on_slowdown) {
  if (comparison.value("verdict", "") != "pass") return 1;
  if (fail_on_slowdown && comparison.value("run_time_verdict", "") != "pass") return 4;
  return 0;
}

// ---------------------------------------------------------------- HTML

namespace {

std::string esc(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '&': out += "&amp;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string fmt(double v, int precision = 6) {
  if (!std::isfinite(v)) return "NaN";
  std::ostringstream o;
  o.precision(precision);
  o << v;
  return o.str();
}

std::string fmt(const json& v) {
  if (v.is_number()) return fmt(v.get<double>(), 10);
  if (v.is_null()) return "&ndash;";
  if (v.is_string()) return esc(v.get<std::string>());
  return esc(v.dump());
}

struct Series {
  std::string name;
  std::string color;
  std::vector<double> x, y;
  bool dashed = false;
};

/// A line/marker plot as inline SVG. log_y plots |y| on a log scale (zeros and NaNs dropped).
std::string svg_plot(const std::string& title, const std::string& xlabel, const std::vector<Series>& series, bool log_y) {
  const double W = 560, H = 280, L = 70, R = 130, T = 28, B = 40;
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  auto ty = [&](double y) { return log_y ? std::log10(std::fabs(y)) : y; };
  auto usable = [&](double y) { return std::isfinite(y) && (!log_y || y != 0.0); };
  for (const auto& s : series)
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      if (!usable(s.y[i])) continue;
      x0 = std::min(x0, s.x[i]);
      x1 = std::max(x1, s.x[i]);
      y0 = std::min(y0, ty(s.y[i]));
      y1 = std::max(y1, ty(s.y[i]));
    }
  std::ostringstream o;
  o << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << W << "\" height=\"" << H << "\" viewBox=\"0 0 " << W << " "
    << H << "\" role=\"img\"><title>" << esc(title) << "</title>";
  o << "<rect x=\"0\" y=\"0\" width=\"" << W << "\" height=\"" << H << "\" fill=\"#fff\"/>";
  o << "<text x=\"" << L << "\" y=\"18\" font-size=\"13\" font-weight=\"bold\">" << esc(title) << "</text>";
  if (!(x1 >= x0)) {
    o << "<text x=\"" << L << "\" y=\"" << H / 2 << "\" font-size=\"12\">no finite values to plot</text></svg>";
    return o.str();
  }
  if (x1 == x0) { x0 -= 0.5; x1 += 0.5; }
  if (y1 == y0) { const double d = log_y ? 0.5 : std::max(1e-300, std::fabs(y0) * 0.1 + 1e-300); y0 -= d; y1 += d; }
  const double pad = (y1 - y0) * 0.05;
  y0 -= pad;
  y1 += pad;
  auto px = [&](double x) { return L + (x - x0) / (x1 - x0) * (W - L - R); };
  auto py = [&](double y) { return T + (y1 - y) / (y1 - y0) * (H - T - B); };
  o << "<rect x=\"" << L << "\" y=\"" << T << "\" width=\"" << W - L - R << "\" height=\"" << H - T - B
    << "\" fill=\"none\" stroke=\"#888\"/>";
  for (int i = 0; i <= 4; ++i) {
    const double yv = y0 + (y1 - y0) * i / 4.0;
    const double yy = py(yv);
    o << "<line x1=\"" << L << "\" x2=\"" << W - R << "\" y1=\"" << yy << "\" y2=\"" << yy << "\" stroke=\"#eee\"/>";
    o << "<text x=\"" << L - 4 << "\" y=\"" << yy + 4 << "\" font-size=\"10\" text-anchor=\"end\">"
      << (log_y ? "1e" + fmt(yv, 3) : fmt(yv, 4)) << "</text>";
    const double xv = x0 + (x1 - x0) * i / 4.0;
    o << "<text x=\"" << px(xv) << "\" y=\"" << H - B + 14 << "\" font-size=\"10\" text-anchor=\"middle\">" << fmt(xv, 4)
      << "</text>";
  }
  o << "<text x=\"" << (L + W - R) / 2 << "\" y=\"" << H - 6 << "\" font-size=\"11\" text-anchor=\"middle\">" << esc(xlabel)
    << (log_y ? " (y: log10 |value|)" : "") << "</text>";
  int row = 0;
  for (const auto& s : series) {
    std::ostringstream path;
    bool pen = false;
    int n = 0;
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      if (!usable(s.y[i])) { pen = false; continue; }
      path << (pen ? " L" : " M") << px(s.x[i]) << " " << py(ty(s.y[i]));
      pen = true;
      ++n;
    }
    o << "<path d=\"" << path.str() << "\" fill=\"none\" stroke=\"" << s.color << "\" stroke-width=\"1.6\""
      << (s.dashed ? " stroke-dasharray=\"5 3\"" : "") << "/>";
    if (s.x.size() <= 40)
      for (std::size_t i = 0; i < s.x.size(); ++i)
        if (usable(s.y[i]))
          o << "<circle cx=\"" << px(s.x[i]) << "\" cy=\"" << py(ty(s.y[i])) << "\" r=\"" << (s.dashed ? 2.5 : 4)
            << "\" fill=\"" << (s.dashed ? s.color : "none") << "\" stroke=\"" << s.color << "\"/>";
    const double ly = T + 12 + 16 * row++;
    o << "<line x1=\"" << W - R + 10 << "\" x2=\"" << W - R + 30 << "\" y1=\"" << ly << "\" y2=\"" << ly << "\" stroke=\""
      << s.color << "\" stroke-width=\"2\"" << (s.dashed ? " stroke-dasharray=\"5 3\"" : "") << "/>";
    o << "<text x=\"" << W - R + 34 << "\" y=\"" << ly + 4 << "\" font-size=\"11\">" << esc(s.name) << "</text>";
    (void)n;
  }
  o << "</svg>";
  return o.str();
}

constexpr const char* kBaseColor = "#1f5fa8";
constexpr const char* kCandColor = "#d9480f";

void metric_series(const json& points, const std::string& metric, Series& b, Series& c) {
  for (const auto& p : points) {
    for (const auto& m : p.value("metrics", json::array())) {
      if (m.value("metric", "") != metric) continue;
      const double x = p.value("point", 0);
      b.x.push_back(x);
      c.x.push_back(x);
      b.y.push_back(as_number(m.value("baseline", json())));
      c.y.push_back(as_number(m.value("candidate", json())));
    }
  }
}

}  // namespace

std::string comparison_html(const json& cmp) {
  std::ostringstream h;
  const bool pass = cmp.value("verdict", "") == "pass";
  const bool fast = cmp.value("run_time_verdict", "") == "pass";
  h << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>ccmpd comparison: "
    << esc(cmp["baseline"].value("name", "baseline")) << " vs " << esc(cmp["candidate"].value("name", "candidate"))
    << "</title>\n<style>body{font-family:sans-serif;margin:1.5em;max-width:1200px}table{border-collapse:collapse;margin:.5em 0}"
       "td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px;text-align:left}th{background:#f3f3f3}"
       ".pass{color:#1b7a1b;font-weight:bold}.fail{color:#b00020;font-weight:bold}.warn{color:#a66500;font-weight:bold}"
       ".banner{padding:.6em 1em;border-radius:4px;margin:.5em 0}.bp{background:#e6f4e6}.bf{background:#fde8ea}"
       ".plots{display:flex;flex-wrap:wrap;gap:8px}code{font-size:12px}</style></head><body>\n";
  h << "<h1>Comparison: " << esc(cmp["candidate"].value("name", "candidate")) << " against baseline "
    << esc(cmp["baseline"].value("name", "baseline")) << "</h1>\n";
  h << "<div class=\"banner " << (pass ? "bp" : "bf") << "\">Accuracy: <span class=\"" << (pass ? "pass" : "fail") << "\">"
    << (pass ? "PASS" : "ACCURACY REGRESSION") << "</span> &nbsp; Run time: <span class=\"" << (fast ? "pass" : "warn")
    << "\">" << (fast ? "no regression" : "RUN-TIME REGRESSION") << "</span></div>\n";
  const json counts = cmp.value("counts", json::object());
  h << "<p>" << counts.value("points", 0) << " points, " << counts.value("metrics_checked", 0) << " metrics checked, "
    << counts.value("metrics_failed", 0) << " out of tolerance; " << counts.value("accuracy_regressions", 0)
    << " accuracy regression(s), " << counts.value("run_time_regressions", 0) << " run-time regression(s).</p>\n";
  h << "<table><tr><th></th><th>studies</th><th>code version(s)</th></tr>";
  for (const char* side : {"baseline", "candidate"}) {
    h << "<tr><th>" << side << "</th><td>" << esc(cmp[side].value("studies", json::array()).dump()) << "</td><td><code>"
      << esc(cmp[side].value("code_versions", json::array()).dump()) << "</code></td></tr>";
  }
  h << "</table>\n<h2>Tolerances</h2><p>A metric passes when |candidate &minus; baseline| &le; atol + rtol&middot;|baseline|; "
       "the most specific configured name (at '.' boundaries) applies.</p><table><tr><th>metric</th><th>rtol</th><th>atol</th></tr>";
  const json tol = cmp.value("tolerances", json::object());
  h << "<tr><td>(default)</td><td>" << fmt(tol["default"]["rtol"]) << "</td><td>" << fmt(tol["default"]["atol"]) << "</td></tr>";
  const json metric_tols = tol.value("metrics", json::object());  // items() must not outlive its json
  for (const auto& [k, t] : metric_tols.items())
    h << "<tr><td>" << esc(k) << "</td><td>" << fmt(t["rtol"]) << "</td><td>" << fmt(t["atol"]) << "</td></tr>";
  h << "</table><p>Run time: a regression when candidate/baseline wall time &gt; " << fmt(tol["run_time"]["max_ratio"])
    << " (points under " << fmt(tol["run_time"]["min_seconds"]) << " s on both sides are not timed).</p>\n";

  h << "<h2>Accuracy regressions</h2>";
  const json acc = cmp.value("accuracy_regressions", json::array());
  if (acc.empty()) h << "<p class=\"pass\">None.</p>";
  else {
    h << "<table><tr><th>study</th><th>point</th><th>metric</th><th>step</th><th>baseline</th><th>candidate</th><th>|diff|</th>"
         "<th>allowed</th><th>reason</th></tr>";
    for (const auto& a : acc)
      h << "<tr><td>" << fmt(a.value("study", json())) << "</td><td>" << fmt(a.value("point", json())) << " "
        << esc(a.value("label", "")) << "</td><td>" << fmt(a.value("metric", json())) << "</td><td>"
        << fmt(a.value("step", json())) << "</td><td>" << fmt(a.value("baseline", json())) << "</td><td>"
        << fmt(a.value("candidate", json())) << "</td><td>" << fmt(a.value("abs_diff", json())) << "</td><td>"
        << fmt(a.value("allowed", json())) << "</td><td>" << esc(a.value("reason", "")) << "</td></tr>";
    h << "</table>";
  }
  h << "\n<h2>Run-time regressions</h2>";
  const json slow = cmp.value("run_time_regressions", json::array());
  if (slow.empty()) h << "<p class=\"pass\">None.</p>";
  else {
    h << "<table><tr><th>study</th><th>point</th><th>baseline s</th><th>candidate s</th><th>ratio</th></tr>";
    for (const auto& s : slow)
      h << "<tr><td>" << fmt(s["study"]) << "</td><td>" << fmt(s["point"]) << " " << esc(s.value("label", "")) << "</td><td>"
        << fmt(s["baseline_s"]) << "</td><td>" << fmt(s["candidate_s"]) << "</td><td class=\"warn\">" << fmt(s["ratio"])
        << "</td></tr>";
    h << "</table>";
  }

  for (const auto& st : cmp.value("studies", json::array())) {
    const bool sp = st.value("verdict", "") == "pass";
    h << "\n<h2>Study " << esc(st.value("name", "")) << " <small>(" << fmt(st.value("baseline_study", json())) << " &rarr; "
      << fmt(st.value("candidate_study", json())) << ")</small> <span class=\"" << (sp ? "pass" : "fail") << "\">"
      << (sp ? "pass" : "accuracy regression") << "</span></h2>\n";
    const json pts = st.value("points", json::array());
    h << "<table><tr><th>point</th><th>values</th><th>status</th><th>verdict</th><th>metrics out of tolerance</th>"
         "<th>baseline s</th><th>candidate s</th><th>ratio</th><th>spec changed</th></tr>";
    for (const auto& p : pts) {
      int bad = 0;
      for (const auto& m : p.value("metrics", json::array())) bad += m.value("ok", true) ? 0 : 1;
      for (const auto& m : p.value("history", json::array())) bad += m.value("ok", true) ? 0 : 1;
      const json rt = p.value("run_time", json::object());
      const bool pp = p.value("verdict", "") == "pass";
      h << "<tr><td>" << p.value("point", 0) << "</td><td>" << esc(p.value("label", "")) << "</td><td>"
        << esc(p.value("status", "")) << "</td><td class=\"" << (pp ? "pass" : "fail") << "\">" << (pp ? "pass" : "regression")
        << "</td><td>" << bad << "</td><td>" << fmt(rt.value("baseline_s", json())) << "</td><td>"
        << fmt(rt.value("candidate_s", json())) << "</td><td" << (rt.value("regression", false) ? " class=\"warn\"" : "") << ">"
        << fmt(rt.value("ratio", json())) << "</td><td>" << (p.value("spec_changed", false) ? "yes" : "") << "</td></tr>";
    }
    h << "</table>\n<div class=\"plots\">";
    // Scalar metrics across points.
    std::set<std::string> metrics;
    for (const auto& p : pts)
      for (const auto& m : p.value("metrics", json::array()))
        if (m.contains("rtol")) metrics.insert(m.value("metric", ""));
    for (const auto& metric : metrics) {
      Series b{"baseline", kBaseColor, {}, {}, false}, c{"candidate", kCandColor, {}, {}, true};
      metric_series(pts, metric, b, c);
      if (b.x.size() < 1) continue;
      bool positive = true;
      for (double y : b.y) positive = positive && y > 0;
      const bool log_y = metric.rfind("e_r", 0) == 0 || metric.rfind("sum_F", 0) == 0;
      (void)positive;
      h << svg_plot(st.value("name", "") + ": " + metric, "point", {b, c}, log_y);
    }
    // Run time across points.
    {
      Series b{"baseline", kBaseColor, {}, {}, false}, c{"candidate", kCandColor, {}, {}, true};
      for (const auto& p : pts) {
        const json rt = p.value("run_time", json::object());
        if (rt.empty()) continue;
        b.x.push_back(p.value("point", 0));
        c.x.push_back(p.value("point", 0));
        b.y.push_back(as_number(rt.value("baseline_s", json())));
        c.y.push_back(as_number(rt.value("candidate_s", json())));
      }
      if (!b.x.empty()) h << svg_plot(st.value("name", "") + ": wall time (s)", "point", {b, c}, false);
    }
    h << "</div>\n";
    // Histories: e_r per step and every metric out of tolerance.
    for (const auto& p : pts) {
      const json hist = p.value("history", json::array());
      if (hist.empty()) continue;
      h << "<h3>Point " << p.value("point", 0) << " history (" << hist[0].value("steps", 0) << " steps)</h3><div class=\"plots\">";
      for (const auto& m : hist) {
        const std::string metric = m.value("metric", "");
        const bool wanted = metric.rfind("history.e_r", 0) == 0 || metric == "history.F_C" || !m.value("ok", true);
        if (!wanted) continue;
        Series b{"baseline", kBaseColor, {}, {}, false}, c{"candidate", kCandColor, {}, {}, true};
        const json hb = m.value("baseline", json::array()), hc = m.value("candidate", json::array());
        for (std::size_t i = 0; i < hb.size(); ++i) {
          b.x.push_back(static_cast<double>(i));
          c.x.push_back(static_cast<double>(i));
          b.y.push_back(as_number(hb[i]));
          c.y.push_back(as_number(hc[i]));
        }
        h << svg_plot(metric + (m.value("ok", true) ? "" : " (OUT OF TOLERANCE)"), "step", {b, c},
                      metric.rfind("history.e_r", 0) == 0);
      }
      h << "</div>\n<table><tr><th>history metric</th><th>rtol</th><th>atol</th><th>failed steps</th><th>worst step</th>"
           "<th>baseline</th><th>candidate</th></tr>";
      for (const auto& m : hist) {
        const json w = m.value("worst", json::object());
        h << "<tr><td>" << esc(m.value("metric", "")) << "</td><td>" << fmt(m["rtol"]) << "</td><td>" << fmt(m["atol"])
          << "</td><td class=\"" << (m.value("ok", true) ? "pass" : "fail") << "\">" << m.value("failed_steps", 0)
          << "</td><td>" << fmt(w.value("step", json())) << "</td><td>" << fmt(w.value("baseline", json())) << "</td><td>"
          << fmt(w.value("candidate", json())) << "</td></tr>";
      }
      h << "</table>\n";
    }
  }
  h << "<p><small>Generated by ccmpd (format " << esc(cmp.value("format", "")) << ").</small></p></body></html>\n";
  return h.str();
}

}  // namespace ccmpd::server
