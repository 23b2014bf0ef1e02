#include "http/field_routes.hpp"

#include <httplib.h>
#include <zlib.h>

#include <algorithm>
#include <bit>
#include <cstdint>
#include <cstring>
#include <optional>
#include <string>

#include "http/http.hpp"
#include "io/result_file.hpp"
#include "store/store.hpp"
#include "studies/report.hpp"
#include "studies/service.hpp"

namespace ccmpd::server {

static_assert(std::endian::native == std::endian::little, "the binary field form is little-endian float64, written as in memory");

std::vector<std::size_t> decimation_rows(std::size_t rows, std::size_t max_points) {
  std::vector<std::size_t> out;
  if (max_points == 0) return out;
  const std::size_t n = std::min(rows, max_points);
  out.reserve(n);
  for (std::size_t k = 0; k < n; ++k)
    out.push_back(static_cast<std::size_t>(static_cast<unsigned __int128>(k) * rows / n));
  return out;
}

namespace {

/// A field's JSON answer. cpp-httplib 0.11 compresses every JSON answer with brotli at quality 11
/// when the client accepts br (browsers do): 6 s for the 4 MB JSON of a 250,000-node field, 0.3 s
/// with gzip. Answers of 64 KiB and more are therefore gzipped here (zlib level 6) when the client
/// accepts gzip; their type carries a charset parameter, which the library's exact list of
/// compressible types does not match, so that it leaves them as they are.
void set_field_json(const httplib::Request& req, httplib::Response& res, std::string text) {
  constexpr std::size_t gzip_from = 64 * 1024;
  const std::string accept = req.get_header_value("Accept-Encoding");
  if (text.size() < gzip_from || accept.find("gzip") == std::string::npos) {
    res.set_content(std::move(text), "application/json");
    return;
  }
  z_stream z{};
  // windowBits 15 + 16: a gzip wrapper, not zlib's.
  if (deflateInit2(&z, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) != Z_OK) {
    res.set_content(std::move(text), "application/json");
    return;
  }
  std::string out(deflateBound(&z, static_cast<uLong>(text.size())), '\0');
  z.next_in = reinterpret_cast<Bytef*>(text.data());
  z.avail_in = static_cast<uInt>(text.size());
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = static_cast<uInt>(out.size());
  const int rc = deflate(&z, Z_FINISH);
  const std::size_t written = out.size() - z.avail_out;
  deflateEnd(&z);
  if (rc != Z_STREAM_END) {
    res.set_content(std::move(text), "application/json");
    return;
  }
  out.resize(written);
  res.set_header("Content-Encoding", "gzip");
  res.set_header("Vary", "Accept-Encoding");
  res.set_content(std::move(out), "application/json; charset=utf-8");
}

constexpr const char* kProblemType = "application/problem+json";

void send_problem(const httplib::Request& req, httplib::Response& res, int status, const std::string& title,
                  const std::string& detail, const std::vector<Error>& errors = {}) {
  res.status = status;
  res.set_content(response_body(problem(status, title, detail, errors, req.path)), kProblemType);
}

void unprocessable(const httplib::Request& req, httplib::Response& res, const std::string& param, const std::string& why) {
  send_problem(req, res, 422, "Bad Query", param + " " + why, {Error{"/" + param, why, ErrorKind::invalid_spec}});
}

/// A whole number 0 .. limit written in decimal digits only; nullopt otherwise.
std::optional<std::int64_t> whole_number(const std::string& text, std::int64_t limit) {
  if (text.empty() || text.size() > 18 || text.find_first_not_of("0123456789") != std::string::npos) return std::nullopt;
  const std::int64_t v = std::stoll(text);
  if (v > limit) return std::nullopt;
  return v;
}

std::string list_text(const std::vector<std::string>& items, std::size_t limit = 20) {
  std::string out;
  for (std::size_t i = 0; i < items.size() && i < limit; ++i) out += (i ? ", " : "") + items[i];
  if (items.size() > limit) out += ", ... (" + std::to_string(items.size()) + " in all)";
  return out.empty() ? "none" : out;
}

std::string steps_text(const io::FieldIndex& index) {
  std::vector<std::string> s;
  for (const auto& st : index.steps) s.push_back(std::to_string(st.step));
  return list_text(s);
}

/// The job and its stored file, or an answer (404 no job, 409 no file yet) already sent.
std::optional<std::pair<JobRow, std::string>> stored_file(Store& store, const httplib::Request& req, httplib::Response& res) {
  const std::string ref = req.matches[1];
  const auto id = parse_ref(ref, 'j');
  auto job = id > 0 ? store.job(id) : std::nullopt;
  if (!job) {
    send_problem(req, res, 404, "Not Found", "no job " + ref);
    return std::nullopt;
  }
  auto result = job->status == JobStatus::succeeded ? store.result(job->id) : std::nullopt;
  if (!result) {
    send_problem(req, res, 409, "No Result Yet",
                 "job " + job_ref(job->id) + " is " + to_string(job->status) + ": its fields exist once it has succeeded");
    return std::nullopt;
  }
  return std::pair{*job, result->h5_path};
}

/// The file's index. A "ccmpd-result/1" file (written by the service before the engine wrote
/// result.h5) has node and history fields but no steps, no cells and no dim attribute: its dim is
/// the column count of /nodes/coordinates.
Outcome<io::FieldIndex> field_index(const std::string& path) {
  auto index = io::read_field_index(path);
  if (!index) return index;
  if (index->format.rfind("ccmpd-result/", 0) != 0)
    return Error{"", path + " is not a ccmpd result file (format '" + index->format + "')", ErrorKind::io};
  if (index->format == "ccmpd-result/1") {
    if (auto xy = io::read_field(path, "coordinates"); xy && !xy->shape.empty()) {
      index->nodes = xy->shape[0];
      index->dim = xy->shape.size() >= 2 ? static_cast<int>(xy->shape[1]) : 1;
    }
  }
  return index;
}

json index_view(const JobRow& job, const io::FieldIndex& index) {
  json steps = json::array();
  for (const auto& s : index.steps) steps.push_back({{"step", s.step}, {"load", s.load}, {"fields", s.fields}});
  const std::string ref = job_ref(job.id);
  return {{"job", ref},
          {"format", index.format},
          {"scene", index.scene},
          {"dim", index.dim},
          {"nodes", index.nodes},
          {"cells", index.cells},
          {"node_fields", index.node_fields},
          {"history_fields", index.history_fields},
          {"steps", steps},
          {"links", {{"field", "/v1/jobs/" + ref + "/fields/{name}"}, {"result_h5", "/v1/jobs/" + ref + "/result.h5"}}}};
}

enum class FieldKind { snapshot, node, cells, history };

void fields_index(Store& store, const httplib::Request& req, httplib::Response& res) {
  auto stored = stored_file(store, req, res);
  if (!stored) return;
  auto index = field_index(stored->second);
  if (!index)
    return send_problem(req, res, 500, "Result File Unreadable",
                        "cannot read the result file of " + job_ref(stored->first.id) + ": " + format_errors(index.errors()));
  res.status = 200;
  res.set_content(response_body(index_view(stored->first, *index)), "application/json");
}

void one_field(Store& store, const httplib::Request& req, httplib::Response& res) {
  auto stored = stored_file(store, req, res);
  if (!stored) return;
  const std::string name = req.matches[2];
  const std::string ref = job_ref(stored->first.id);

  // The query, checked before the file is read.
  std::optional<int> step;
  if (req.has_param("step")) {
    const auto v = whole_number(req.get_param_value("step"), 999999);
    if (!v) return unprocessable(req, res, "step", "must be a whole number 0 to 999999 (a stored snapshot step), not '" +
                                                       req.get_param_value("step") + "'");
    step = static_cast<int>(*v);
  }
  std::optional<std::size_t> max_points;
  if (req.has_param("max_points")) {
    const auto v = whole_number(req.get_param_value("max_points"), 1000000000);
    if (!v || *v < 1)
      return unprocessable(req, res, "max_points", "must be a whole number 1 to 1000000000, not '" + req.get_param_value("max_points") + "'");
    max_points = static_cast<std::size_t>(*v);
  }
  const std::string format = req.has_param("format") ? req.get_param_value("format") : "json";
  if (format != "json" && format != "binary") return unprocessable(req, res, "format", "must be json or binary, not '" + format + "'");

  auto index = field_index(stored->second);
  if (!index)
    return send_problem(req, res, 500, "Result File Unreadable", "cannot read the result file of " + ref + ": " + format_errors(index.errors()));

  // Which kind of array the name is.
  FieldKind kind;
  std::vector<std::string> snapshot_names;
  for (const auto& s : index->steps)
    for (const auto& f : s.fields)
      if (std::find(snapshot_names.begin(), snapshot_names.end(), f) == snapshot_names.end()) snapshot_names.push_back(f);
  const auto has = [](const std::vector<std::string>& v, const std::string& x) { return std::find(v.begin(), v.end(), x) != v.end(); };
  if (name == "cells") {
    if (index->cells == 0) return send_problem(req, res, 404, "Not Found", "the result of " + ref + " has no cells (/mesh/cells)");
    kind = FieldKind::cells;
  } else if (name.rfind("history/", 0) == 0) {
    if (!has(index->history_fields, name.substr(8)))
      return send_problem(req, res, 404, "Not Found", "no history field " + name.substr(8) + " in the result of " + ref +
                                                          "; history fields: " + list_text(index->history_fields));
    kind = FieldKind::history;
  } else if (has(index->node_fields, name)) {
    kind = FieldKind::node;
  } else if (has(snapshot_names, name)) {
    kind = FieldKind::snapshot;
  } else {
    std::vector<std::string> all = snapshot_names;
    all.insert(all.end(), index->node_fields.begin(), index->node_fields.end());
    if (index->cells > 0) all.push_back("cells");
    all.push_back("history/<key>");
    return send_problem(req, res, 404, "Not Found", "no field " + name + " in the result of " + ref + "; fields: " + list_text(all));
  }
  if (kind == FieldKind::cells && max_points)
    return unprocessable(req, res, "max_points", "is refused for cells: cells are not decimated (a decimated mesh has no cells)");
  if (kind != FieldKind::snapshot && step)
    return unprocessable(req, res, "step", "applies to the snapshot fields only (" + list_text(snapshot_names) + "), not to " + name);
  if (kind == FieldKind::snapshot) {
    if (!step) return unprocessable(req, res, "step", "is required for the snapshot field " + name + "; stored steps: " + steps_text(*index));
    const auto it = std::find_if(index->steps.begin(), index->steps.end(), [&](const io::StepInfo& s) { return s.step == *step; });
    if (it == index->steps.end())
      return send_problem(req, res, 404, "Not Found", "no step " + std::to_string(*step) + " in the result of " + ref +
                                                          "; stored steps: " + steps_text(*index));
    if (!has(it->fields, name))
      return send_problem(req, res, 404, "Not Found", "step " + std::to_string(*step) + " of " + ref + " has no field " + name +
                                                          "; its fields: " + list_text(it->fields));
  }

  auto field = io::read_field(stored->second, name, kind == FieldKind::snapshot ? step : std::nullopt);
  if (!field) {
    const bool missing = field.errors().front().kind == ErrorKind::invalid_spec;
    return send_problem(req, res, missing ? 404 : 500, missing ? "Not Found" : "Result File Unreadable",
                        "cannot read " + name + " of " + ref + ": " + format_errors(field.errors()));
  }
  const std::size_t rows = field->shape.empty() ? 0 : field->shape[0];
  const std::size_t cols = field->shape.size() >= 2 ? field->shape[1] : 1;
  if (field->data.size() != rows * cols)
    return send_problem(req, res, 500, "Result File Unreadable", name + " of " + ref + " has a shape that does not match its data");

  // Decimation: the same rows for every field of the file.
  const bool decimated = max_points && *max_points < rows;
  std::vector<std::size_t> kept;
  std::vector<double> data;
  if (decimated) {
    kept = decimation_rows(rows, *max_points);
    data.reserve(kept.size() * cols);
    for (const std::size_t r : kept) data.insert(data.end(), field->data.begin() + static_cast<std::ptrdiff_t>(r * cols),
                                                 field->data.begin() + static_cast<std::ptrdiff_t>((r + 1) * cols));
  } else {
    data = std::move(field->data);
  }
  const std::size_t out_rows = decimated ? kept.size() : rows;

  res.status = 200;
  res.set_header("X-Field-Shape", std::to_string(out_rows) + "," + std::to_string(cols));
  res.set_header("X-Field-Total-Rows", std::to_string(rows));
  if (decimated) res.set_header("X-Field-Nodes", std::to_string(kept.size()));
  if (format == "binary") {
    std::string bytes(data.size() * sizeof(double), '\0');
    if (!data.empty()) std::memcpy(bytes.data(), data.data(), bytes.size());
    res.set_content(std::move(bytes), "application/octet-stream");
    return;
  }
  json body = {{"job", ref}, {"name", name}, {"step", step ? json(*step) : json()},
               {"shape", {out_rows, cols}}, {"total_rows", rows}};
  if (decimated) body["nodes"] = kept;
  if (kind == FieldKind::cells) {
    std::vector<std::int64_t> ints(data.begin(), data.end());
    body["data"] = std::move(ints);
  } else {
    body["data"] = std::move(data);
  }
  // Compact (no indentation): a field is an array of up to millions of numbers.
  set_field_json(req, res, body.dump(-1, ' ', false, json::error_handler_t::replace) + "\n");
}

}  // namespace

void register_field_routes(httplib::Server& server, Store& store) {
  server.Get(R"(/v1/jobs/([^/]+)/fields)",
             [&store](const httplib::Request& req, httplib::Response& res) { fields_index(store, req, res); });
  server.Get(R"(/v1/jobs/([^/]+)/fields/(.+))",
             [&store](const httplib::Request& req, httplib::Response& res) { one_field(store, req, res); });
}

}  // namespace ccmpd::server
