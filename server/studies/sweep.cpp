#include "studies/sweep.hpp"

#include <algorithm>
#include <atomic>
#include <exception>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <thread>
#include <unordered_map>
#include <utility>

#include "core/json_pointer.hpp"
#include "scenes/run.hpp"
#include "spec/spec.hpp"

namespace ccmpd::server {

std::string study_text(const json& study, const char* key, const std::string& fallback) {
  if (!study.is_object()) return fallback;
  const auto it = study.find(key);
  return it != study.end() && it->is_string() ? it->get<std::string>() : fallback;
}

namespace {

Error invalid(std::string pointer, std::string reason) { return Error{std::move(pointer), std::move(reason), ErrorKind::invalid_spec}; }

std::string sweep_pointer(const std::string& key) { return "/sweep/" + escape_pointer_token(key); }

/// The reference tokens of an RFC 6901 pointer, unescaped (~1 is '/', ~0 is '~').
std::vector<std::string> pointer_tokens(const std::string& pointer) {
  std::vector<std::string> out;
  std::size_t at = 1;
  while (at <= pointer.size() && !pointer.empty()) {
    const std::size_t next = pointer.find('/', at);
    std::string t = pointer.substr(at, next == std::string::npos ? std::string::npos : next - at);
    for (std::size_t k = 0; (k = t.find('~', k)) != std::string::npos; ++k) t.replace(k, 2, t.compare(k, 2, "~1") == 0 ? "/" : "~");
    out.push_back(std::move(t));
    if (next == std::string::npos) break;
    at = next + 1;
  }
  return out;
}

/// A sweep may replace an array element or append one (index = size or "-"), never pad an array:
/// "/pd_region/min/1000000" would otherwise allocate a million nulls in every point.
bool pads_an_array(const json& doc, const std::string& pointer, std::string& why) {
  const json* node = &doc;  // null once the pointer leaves what exists: the rest is created
  for (const std::string& t : pointer_tokens(pointer)) {
    const bool numeric = !t.empty() && t.size() <= 9 && t.find_first_not_of("0123456789") == std::string::npos;
    if (node != nullptr && node->is_array()) {
      if (t == "-") { node = nullptr; continue; }
      if (!numeric || std::stoul(t) > node->size()) {
        why = "array index '" + t + "' is past the end of an array of " + std::to_string(node->size()) +
              " (a sweep may replace an element or append one at index " + std::to_string(node->size()) + ")";
        return true;
      }
      node = std::stoul(t) == node->size() ? nullptr : &(*node)[std::stoul(t)];
    } else if (node != nullptr && node->is_object()) {
      node = node->contains(t) ? &(*node)[t] : nullptr;
    } else {
      // Created below a missing (or scalar) value: a numeric token makes an array of that many nulls.
      if (t.find_first_not_of("0123456789") == std::string::npos && t != "0") {
        why = "array index '" + t + "' below a value that does not exist yet (only 0 can start a new array)";
        return true;
      }
      node = nullptr;
    }
  }
  return false;
}

/// Writes value at pointer into doc (null removes the key).
bool apply(json& doc, const std::string& pointer, const json& value, std::string& why) {
  try {
    if (pads_an_array(doc, pointer, why)) return false;
    const json::json_pointer ptr(pointer);
    if (value.is_null()) {
      if (doc.contains(ptr)) {
        json& parent = doc[ptr.parent_pointer()];
        const std::string last = ptr.back();
        if (parent.is_object()) parent.erase(last);
        else if (parent.is_array()) parent.erase(static_cast<std::size_t>(std::stoul(last)));
      }
      return true;
    }
    doc[ptr] = value;
    return true;
  } catch (const std::exception& e) {
    why = e.what();
    return false;
  }
}

/// A sweep that passed its structure checks: the keys (in key order), their lists, the point count.
struct SweepPlan {
  std::string mode = "product";
  std::vector<std::string> keys;
  std::vector<const json*> lists;
  std::size_t count = 1;
};

Outcome<SweepPlan> plan_sweep(const json& study, std::size_t max_points) {
  std::vector<Error> errors;
  if (!study.is_object()) return invalid("", "a study must be a JSON object with base, sweep and mode");
  for (const auto& [key, value] : study.items()) {
    if (key != "base" && key != "sweep" && key != "mode" && key != "name" && key != "description")
      errors.push_back(invalid("/" + escape_pointer_token(key), "unknown key (allowed: base, sweep, mode, name, description)"));
  }
  if (!study.contains("base")) errors.push_back(invalid("/base", "missing: the base spec"));
  else if (!study["base"].is_object()) errors.push_back(invalid("/base", "must be a spec object"));
  SweepPlan plan;
  if (study.contains("mode")) {
    if (!study["mode"].is_string() || (study["mode"] != "product" && study["mode"] != "zip"))
      errors.push_back(invalid("/mode", "must be \"product\" or \"zip\""));
    else plan.mode = study["mode"].get<std::string>();
  }
  // Both are listed and shown verbatim: strings of bounded size only.
  const std::pair<const char*, std::size_t> texts[] = {{"name", kMaxStudyName}, {"description", kMaxStudyDescription}};
  for (const auto& [key, limit] : texts) {
    const auto it = study.find(key);
    if (it == study.end()) continue;
    if (!it->is_string()) errors.push_back(invalid(std::string("/") + key, "must be a string"));
    else if (it->get_ref<const std::string&>().size() > limit)
      errors.push_back(invalid(std::string("/") + key, "must be at most " + std::to_string(limit) + " bytes long"));
  }
  static const json no_sweep = json::object();
  const json* sweep = &no_sweep;
  if (study.contains("sweep")) {
    if (!study["sweep"].is_object()) errors.push_back(invalid("/sweep", "must be an object of JSON Pointer -> array of values"));
    else sweep = &study["sweep"];
  }
  for (const auto& [key, values] : sweep->items()) {
    if (key.empty() || key[0] != '/') {
      errors.push_back(invalid(sweep_pointer(key), "the key must be a JSON Pointer into the base spec, e.g. \"/grid/dx\""));
      continue;
    }
    try {
      (void)json::json_pointer(key);
    } catch (const std::exception& e) {
      errors.push_back(invalid(sweep_pointer(key), std::string("not a valid JSON Pointer: ") + e.what()));
      continue;
    }
    if (!values.is_array() || values.empty())
      errors.push_back(invalid(sweep_pointer(key), "must be a non-empty array of values"));
  }
  if (!errors.empty()) return errors;

  for (const auto& [key, values] : sweep->items()) {
    plan.keys.push_back(key);
    plan.lists.push_back(&values);
  }
  const auto size = [&](std::size_t k) { return plan.lists[k]->size(); };
  if (plan.mode == "zip" && !plan.keys.empty()) {
    plan.count = size(0);
    for (std::size_t k = 1; k < plan.keys.size(); ++k) {
      if (size(k) != plan.count)
        errors.push_back(invalid(sweep_pointer(plan.keys[k]), "zip needs lists of equal length: " + std::to_string(size(k)) +
                                                                  " values here, " + std::to_string(plan.count) + " at " +
                                                                  sweep_pointer(plan.keys.front())));
    }
    if (!errors.empty()) return errors;
  } else {
    for (std::size_t k = 0; k < plan.keys.size(); ++k) {
      if (plan.count > max_points) break;
      plan.count *= size(k);
    }
  }
  if (plan.count > max_points)
    return invalid("/sweep", "the sweep has " + std::to_string(plan.count) + " points or more; at most " +
                                 std::to_string(max_points) + " are allowed");
  return plan;
}

/// Point p's index into each key's list: product, the last key (in key order) varies fastest;
/// zip, index p in every list.
std::vector<std::size_t> point_index(const SweepPlan& plan, std::size_t p) {
  std::vector<std::size_t> index(plan.keys.size());
  std::size_t rest = p;
  for (std::size_t k = plan.keys.size(); k-- > 0;) {
    if (plan.mode == "zip") index[k] = p;
    else { index[k] = rest % plan.lists[k]->size(); rest /= plan.lists[k]->size(); }
  }
  return index;
}

/// The swept values {pointer: value} of a point.
json point_values(const SweepPlan& plan, const std::vector<std::size_t>& index) {
  json values = json::object();
  for (std::size_t k = 0; k < plan.keys.size(); ++k) values[plan.keys[k]] = (*plan.lists[k])[index[k]];
  return values;
}

/// The indices {pointer: index in the sweep's list} of a point's values.
json point_indices(const SweepPlan& plan, const std::vector<std::size_t>& index) {
  json indices = json::object();
  for (std::size_t k = 0; k < plan.keys.size(); ++k) indices[plan.keys[k]] = index[k];
  return indices;
}

/// The point's spec: base with each swept value written at its pointer; the values that cannot be
/// written are errors named by the point's own index.
json point_spec(const json& base, const SweepPlan& plan, const std::vector<std::size_t>& index, std::vector<Error>& errors) {
  json spec = base;
  for (std::size_t k = 0; k < plan.keys.size(); ++k) {
    std::string why;
    if (!apply(spec, plan.keys[k], (*plan.lists[k])[index[k]], why))
      errors.push_back(invalid(sweep_pointer(plan.keys[k]) + "/" + std::to_string(index[k]),
                               "cannot write this value into the base spec: " + why));
  }
  return spec;
}

}  // namespace

Outcome<std::vector<SweepPoint>> expand_sweep(const json& study, std::size_t max_points) {
  auto plan = plan_sweep(study, max_points);
  if (!plan) return plan.errors();
  std::vector<Error> errors;
  std::vector<SweepPoint> points;
  points.reserve(plan->count);
  for (std::size_t p = 0; p < plan->count; ++p) {
    SweepPoint point;
    const auto index = point_index(*plan, p);
    point.values = point_values(*plan, index);
    point.indices = point_indices(*plan, index);
    point.spec = point_spec(study["base"], *plan, index, errors);
    points.push_back(std::move(point));
  }
  if (!errors.empty()) return errors;
  return points;
}

Outcome<NewJob> prepare_job(const json& spec_doc, ExpressionCheckMemo* memo) {
  auto spec = parse_spec(spec_doc, memo);
  if (!spec) return spec.errors();
  NewJob job;
  job.spec_hash = spec_hash(*spec);
  job.spec = std::move(spec->doc);
  job.scene = std::move(spec->scene);
  return job;
}

namespace {

/// One distinct point as prepare_jobs leaves it: the values that could not be written into the
/// base, or else the checked job.
struct PreparedPoint {
  std::vector<Error> write_errors;
  std::optional<Outcome<NewJob>> job;
};

// Builds and checks the points at `which` (their spec is made, checked and dropped: the job keeps
// the resolved one), spread over the machine's cores for a large study (each point is checked on
// its own; parse_spec already serves concurrent requests).
std::vector<PreparedPoint> prepare_jobs(const json& base, const SweepPlan& plan, const std::vector<std::size_t>& which) {
  std::vector<PreparedPoint> out(which.size());
  ExpressionCheckMemo memo;  // the points of a study mostly share their displacement expressions
  std::atomic<std::size_t> next{0};
  std::mutex failed_mutex;
  std::exception_ptr failed;  // the first exception of any thread, rethrown to the caller
  auto work = [&] {
    try {
      for (std::size_t k; (k = next.fetch_add(1)) < which.size();) {
        const json spec = point_spec(base, plan, point_index(plan, which[k]), out[k].write_errors);
        if (out[k].write_errors.empty()) out[k].job.emplace(prepare_job(spec, &memo));
      }
    } catch (...) {
      std::lock_guard lock(failed_mutex);
      if (!failed) failed = std::current_exception();
      next = which.size();
    }
  };
  const std::size_t threads = std::min<std::size_t>(std::max(1u, std::thread::hardware_concurrency()), 1 + which.size() / 256);
  std::vector<std::thread> pool;
  for (std::size_t t = 1; t < threads; ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  if (failed) std::rethrow_exception(failed);
  return out;
}

}  // namespace

Outcome<PreparedStudy> prepare_study(const json& study, std::size_t max_points) {
  auto plan = plan_sweep(study, max_points);
  if (!plan) return plan.errors();
  const json& base = study["base"];
  PreparedStudy out;
  out.mode = plan->mode;
  const std::size_t n = plan->count;
  // Points with equal values are equal specs (the same base, the same keys): each distinct one is
  // built, checked and hashed once, and its points share one job (first[i]: the first point with
  // point i's values; slot[i]: first[i]'s place in `distinct`). A 10,000-point zip of one value
  // is then one spec, not 10,000 copies of it.
  std::vector<json> values(n);
  std::vector<std::string> values_text(n);
  std::vector<std::size_t> first(n), slot(n), distinct;
  {
    std::unordered_map<std::string, std::size_t> seen_values;
    for (std::size_t i = 0; i < n; ++i) {
      values[i] = point_values(*plan, point_index(*plan, i));
      values_text[i] = values[i].dump();
      const auto [at, added] = seen_values.emplace(values_text[i], i);
      first[i] = at->second;
      if (added) distinct.push_back(i);
      slot[i] = added ? distinct.size() - 1 : slot[first[i]];
    }
  }
  auto prepared = prepare_jobs(base, *plan, distinct);

  std::vector<Error> errors;
  // Values that cannot be written are reported for every point, as expand_sweep does (a repeated
  // value named at each of its own indices), before any check of a spec.
  for (std::size_t i = 0; i < n; ++i) {
    if (prepared[slot[i]].write_errors.empty()) continue;
    if (first[i] == i) errors.insert(errors.end(), prepared[slot[i]].write_errors.begin(), prepared[slot[i]].write_errors.end());
    else (void)point_spec(base, *plan, point_index(*plan, i), errors);
  }
  if (!errors.empty()) return errors;

  std::vector<std::shared_ptr<const NewJob>> jobs(distinct.size());
  std::set<std::pair<std::string, std::string>> seen;
  std::string hash_input = out.mode + "\n";
  out.points.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    Outcome<NewJob>& job = *prepared[slot[i]].job;
    if (!job) {
      if (first[i] != i) continue;  // a repeated invalid point would only repeat errors already kept
      const auto index = point_index(*plan, i);
      for (const auto& e : job.errors()) {
        // Name the study's own pointer: the swept value if the error lies under a swept key.
        std::string where = "/base" + e.pointer;
        for (std::size_t k = 0; k < plan->keys.size(); ++k) {
          const std::string& key = plan->keys[k];
          if (e.pointer == key || e.pointer.rfind(key + "/", 0) == 0) {
            // The point's own index: a zip sweep repeats values (null in several places, say).
            where = sweep_pointer(key) + "/" + std::to_string(index[k]);
            break;
          }
        }
        if (!seen.insert({where, e.reason}).second) continue;
        errors.push_back(invalid(where, "point " + std::to_string(i) + " " + values_text[i] + ": " + e.pointer + ": " + e.reason));
      }
      continue;
    }
    if (!errors.empty()) continue;  // nothing is stored: the remaining points only add their errors
    auto& shared = jobs[slot[i]];
    if (!shared) shared = std::make_shared<const NewJob>(std::move(*job));  // job is spent: read shared below
    hash_input += values_text[i] + " " + shared->spec_hash + "\n";
    out.points.push_back({std::move(values[i]), shared});
  }
  if (!errors.empty()) return errors;
  out.hash = sha256_hex(hash_input);
  return out;
}

}  // namespace ccmpd::server
