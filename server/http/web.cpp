#include "http/web.hpp"

#include <httplib.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>

#include "store/h5_result.hpp"
#include "http/http.hpp"
#include "studies/report.hpp"
#include "studies/service.hpp"
#include "store/store.hpp"
#include "studies/sweep.hpp"
#include "http/web_embedded.hpp"

namespace ccmpd::server {

namespace {

std::string content_type(const std::string& path) {
  static const std::map<std::string, std::string> types = {
      {".html", "text/html; charset=utf-8"}, {".js", "text/javascript; charset=utf-8"},
      {".css", "text/css; charset=utf-8"},   {".json", "application/json"},
      {".svg", "image/svg+xml"},             {".png", "image/png"},
      {".ico", "image/x-icon"},              {".txt", "text/plain; charset=utf-8"}};
  const auto dot = path.rfind('.');
  if (dot != std::string::npos) {
    const auto it = types.find(path.substr(dot));
    if (it != types.end()) return it->second;
  }
  return "application/octet-stream";
}

std::string regex_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (std::string("\\^$.|?*+()[]{}").find(c) != std::string::npos) out += '\\';
    out += c;
  }
  return out;
}

void send(httplib::Response& res, int status, const json& body) {
  res.status = status;
  res.set_content(response_body(body), "application/json");
}

void not_found(const httplib::Request& req, httplib::Response& res, const std::string& detail) {
  res.status = 404;
  res.set_content(response_body(problem(404, "Not Found", detail, {}, req.path)), "application/problem+json");
}

/// Counts, done flag and progress (finished points count 1, running ones their fraction). Reads
/// no results: the list is polled.
json study_summary(Store& store, const StudyRow& study) {
  auto counts = store.study_counts(study.id);
  std::size_t npoints = 0;
  double progress = 0;
  for (const auto& [status, n] : counts) {
    npoints += static_cast<std::size_t>(n);
    if (is_final_status(status)) progress += n;
  }
  JobFilter running;
  running.status = JobStatus::running;
  running.study = study.id;
  running.limit = 500;
  for (;;) {
    const auto rows = store.jobs(running);
    for (const auto& j : rows) progress += std::min(1.0, std::max(0.0, j.progress));
    if (static_cast<int>(rows.size()) < running.limit) break;
    running.after_id = rows.back().id;
  }
  const std::string ref = study_ref(study.id);
  json v = {{"id", ref},
            {"name", study_text(study.doc, "name")},
            {"description", study_text(study.doc, "description")},
            {"mode", study.mode},
            {"created_at", study.created_at},
            {"points", npoints},
            {"counts", counts},
            {"done", all_final(counts)},
            {"progress", npoints == 0 ? 1.0 : progress / static_cast<double>(npoints)},
            {"links", {{"self", "/v1/studies/" + ref}, {"report", "/v1/studies/" + ref + "/report"}}}};
  if (study.doc.contains("base") && study.doc["base"].is_object()) v["scene"] = study.doc["base"].value("scene", "");
  json keys = json::array();
  if (study.doc.contains("sweep") && study.doc["sweep"].is_object())
    for (const auto& [k, val] : study.doc["sweep"].items()) keys.push_back(k);
  v["sweep_keys"] = keys;
  return v;
}

json examples() {
  json list = json::array();
  for (const auto* f = embedded::example_files; f->path; ++f) {
    const std::string text(reinterpret_cast<const char*>(f->data), f->size);
    json doc = json::parse(text, nullptr, false);
    if (doc.is_discarded() || !doc.is_object()) continue;
    const bool study = doc.contains("base") && doc.contains("sweep");
    if (!study && !doc.contains("scene")) continue;  // other JSON files of jobs/ (e.g. suite lists)
    std::string name = f->path;
    if (name.rfind("jobs/", 0) == 0) name = name.substr(5);
    if (name.size() > 5 && name.substr(name.size() - 5) == ".json") name.resize(name.size() - 5);
    list.push_back({{"path", f->path}, {"name", name}, {"kind", study ? "study" : "spec"},
                    {"scene", study ? doc["base"].value("scene", "") : doc.value("scene", "")}, {"doc", doc}});
  }
  return list;
}

}  // namespace

void register_web_routes(httplib::Server& server, Store& store, const StoreGet& get_from_store) {
  using httplib::Request;
  using httplib::Response;

  get_from_store("/v1/studies", [&store](const Request&, Response& res) {
    json list = json::array();
    for (const auto& s : store.studies()) list.push_back(study_summary(store, s));
    send(res, 200, {{"studies", list}});
  });

  server.Get("/v1/examples", [](const Request&, Response& res) { send(res, 200, {{"examples", examples()}}); });

  server.Get(R"(/v1/jobs/([^/]+)/nodes)", [&store](const Request& req, Response& res) {
    const auto id = parse_ref(req.matches[1], 'j');
    auto job = id > 0 ? store.job(id) : std::nullopt;
    if (!job) return not_found(req, res, "no job " + std::string(req.matches[1]));
    auto result = store.result(job->id);
    if (!result) return not_found(req, res, "job " + job_ref(job->id) + " has no result (status " + to_string(job->status) + ")");
    auto file = read_result_file(result->h5_path);
    if (!file) return not_found(req, res, "cannot read the result file of " + job_ref(job->id));
    const json& nodes = (*file).contains("nodes") ? (*file)["nodes"] : json::object();
    json coords = nodes.contains("coordinates") && nodes["coordinates"].is_object() ? nodes["coordinates"] : json();
    json reactions = nodes.contains("reactions") && nodes["reactions"].is_object() ? nodes["reactions"] : json();
    json oob = nodes.contains("out_of_balance") && nodes["out_of_balance"].is_object() ? nodes["out_of_balance"] : json();
    int dim = 1;
    if (coords.is_object() && coords["shape"].size() == 2) dim = coords["shape"][1].get<int>();
    json body = {{"id", job_ref(job->id)}, {"dim", dim},
                 {"coordinates", coords.is_object() ? coords["data"] : json::array()},
                 {"reactions", reactions.is_object() ? reactions["data"] : json::array()},
                 {"what", "node coordinates, reactions F = K u and (plate2d) the out-of-balance map b, n x dim, row-major, from result.h5"}};
    if (oob.is_object()) body["out_of_balance"] = oob["data"];
    send(res, 200, body);
  });

  server.Get(R"(/v1/jobs/([^/]+)/spec)", [&store](const Request& req, Response& res) {
    const auto id = parse_ref(req.matches[1], 'j');
    auto job = id > 0 ? store.job(id) : std::nullopt;
    if (!job) return not_found(req, res, "no job " + std::string(req.matches[1]));
    send(res, 200, {{"id", job_ref(job->id)}, {"spec_sha256", job->spec_hash}, {"spec", job->spec}});
  });

  // Static files: embedded at build time; CCMPD_WEB_STATIC=DIR serves a directory instead (editing
  // the dashboard without rebuilding). Mount points are looked up before the handlers below.
  if (const char* dir = std::getenv("CCMPD_WEB_STATIC"); dir && *dir && std::filesystem::is_directory(dir))
    server.set_mount_point("/", dir);
  for (const auto* f = embedded::web_files; f->path; ++f) {
    const std::string path = f->path;
    const std::string body(reinterpret_cast<const char*>(f->data), f->size);
    // Third-party files (vendor/: plotly.js, 4.8 MB) go out uncompressed: httplib compresses text/*
    // with brotli at its highest quality when the browser accepts br, which takes ~35 s for plotly
    // on a busy machine; "application/javascript; charset=utf-8" is a script type that it leaves alone.
    const bool vendor = path.rfind("vendor/", 0) == 0;
    const std::string type = vendor && path.size() > 3 && path.substr(path.size() - 3) == ".js" ? "application/javascript; charset=utf-8"
                                                                                               : content_type(path);
    auto handler = [body, type](const Request&, Response& res) {
      res.status = 200;
      res.set_header("Cache-Control", "no-cache");
      res.set_content(body, type);
    };
    server.Get("/" + regex_escape(path), handler);
    if (path == "index.html") server.Get("/", handler);
  }
}

}  // namespace ccmpd::server
