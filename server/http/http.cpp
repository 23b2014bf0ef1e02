#include "http/http.hpp"

#include <httplib.h>
#include <openssl/crypto.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>

#include <algorithm>
#include <chrono>
#include <mutex>
#include <cctype>
#include <cstdio>
#include <fstream>
#include <cmath>
#include <optional>
#include <regex>
#include <thread>
#include <sstream>

#include "http/answer_cache.hpp"
#include "http/compare_routes.hpp"
#include "http/connection_pool.hpp"
#include "http/field_routes.hpp"
#include "jobs/attempt.hpp"
#include "studies/crack_figures.hpp"
#include "studies/report.hpp"
#include "server_generated.hpp"
#include "studies/service.hpp"
#include "spec/spec.hpp"
#include "studies/sweep.hpp"
#include "store/text_file.hpp"
#include "http/web.hpp"

namespace ccmpd::server {

const char* openapi_text() { return generated::openapi; }

namespace {

constexpr const char* kProblemType = "application/problem+json";

std::string slug(int status) {
  switch (status) {
    case 400: return "malformed-request";
    case 401: return "unauthorized";
    case 404: return "not-found";
    case 405: return "method-not-allowed";
    case 409: return "conflict";
    case 411: return "length-required";
    case 413: return "payload-too-large";
    case 415: return "unsupported-media-type";
    case 422: return "invalid-spec";
    case 503: return "store-unavailable";
    default: return "error-" + std::to_string(status);
  }
}

/// Strict UTF-8 (RFC 3629): no overlong forms, no surrogates, nothing above U+10FFFF.
bool valid_utf8(const std::string& s) {
  const auto* p = reinterpret_cast<const unsigned char*>(s.data());
  const auto* end = p + s.size();
  while (p < end) {
    const unsigned char c = *p;
    std::size_t n = 0;
    unsigned char lo = 0x80, hi = 0xbf;  // the range of the second byte
    if (c < 0x80) { ++p; continue; }
    if (c >= 0xc2 && c <= 0xdf) n = 1;
    else if (c == 0xe0) { n = 2; lo = 0xa0; }
    else if (c >= 0xe1 && c <= 0xec) n = 2;
    else if (c == 0xed) { n = 2; hi = 0x9f; }
    else if (c >= 0xee && c <= 0xef) n = 2;
    else if (c == 0xf0) { n = 3; lo = 0x90; }
    else if (c >= 0xf1 && c <= 0xf3) n = 3;
    else if (c == 0xf4) { n = 3; hi = 0x8f; }
    else return false;
    if (static_cast<std::size_t>(end - p) <= n) return false;
    if (p[1] < lo || p[1] > hi) return false;
    for (std::size_t k = 2; k <= n; ++k)
      if (p[k] < 0x80 || p[k] > 0xbf) return false;
    p += n + 1;
  }
  return true;
}

/// Why the decoded path or a query parameter cannot be handled, if so. Checked before routing so
/// that no handler (or log line) ever sees such bytes.
std::optional<std::string> unusable_text(const httplib::Request& req) {
  if (!valid_utf8(req.path)) return "the request path is not valid UTF-8";
  for (unsigned char ch : req.path) {
    if (ch < 0x20 || ch == 0x7f) {
      char hex[8];
      std::snprintf(hex, sizeof hex, "0x%02x", ch);
      return std::string("the request path contains the control character ") + hex;
    }
  }
  for (const auto& [key, value] : req.params) {
    if (!valid_utf8(key)) return "a query parameter name is not valid UTF-8";
    if (!valid_utf8(value)) return "the query parameter '" + key + "' is not valid UTF-8";
  }
  return std::nullopt;
}

/// Printable ASCII for a log line (other bytes as \xNN), at most limit bytes of the input.
std::string printable(const std::string& s, std::size_t limit = 300) {
  std::string out;
  for (std::size_t i = 0; i < s.size() && i < limit; ++i) {
    const auto ch = static_cast<unsigned char>(s[i]);
    if (ch >= 0x20 && ch < 0x7f) {
      out += static_cast<char>(ch);
    } else {
      char hex[8];
      std::snprintf(hex, sizeof hex, "\\x%02x", ch);
      out += hex;
    }
  }
  if (s.size() > limit) out += "...";
  return out;
}

void send_problem(httplib::Response& res, const httplib::Request& req, int status, const std::string& title,
                  const std::string& detail, const std::vector<Error>& errors = {}) {
  res.status = status;
  res.set_content(response_body(problem(status, title, detail, errors, req.path)), kProblemType);
}

/// The methods of every documented path (schemas/openapi.json, which Http.EveryOpenApiOperationHasARoute
/// keeps equal to the routes): a known path asked with another method is a 405 naming them in Allow.
class AllowedMethods {
 public:
  explicit AllowedMethods(const char* openapi) {
    const json doc = json::parse(openapi, nullptr, false);
    if (doc.is_discarded() || !doc.contains("paths") || !doc["paths"].is_object()) return;
    for (const auto& [path, item] : doc["paths"].items()) {
      std::string pattern;
      for (std::size_t i = 0; i < path.size(); ++i) {
        const char ch = path[i];
        if (ch == '{') {
          const auto close = path.find('}', i);
          if (close == std::string::npos) break;
          pattern += "[^/]+";
          i = close;
        } else if (std::string_view(".^$|()[]*+?\\").find(ch) != std::string_view::npos) {
          pattern += '\\';
          pattern += ch;
        } else {
          pattern += ch;
        }
      }
      std::vector<std::string> methods;
      for (const auto& [method, op] : item.items()) {
        if (method == "parameters") continue;
        std::string upper;
        for (char c : method) upper += static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
        methods.push_back(upper);
        if (upper == "GET") methods.push_back("HEAD");
      }
      routes_.push_back({std::regex(pattern), std::move(methods)});
    }
  }
  /// The methods of the documented paths matching path, in a fixed order; empty when none does.
  std::vector<std::string> of(const std::string& path) const {
    std::vector<std::string> out;
    for (const auto& [pattern, methods] : routes_) {
      if (!std::regex_match(path, pattern)) continue;
      for (const auto& m : methods)
        if (std::find(out.begin(), out.end(), m) == out.end()) out.push_back(m);
    }
    static const std::vector<std::string> order = {"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE"};
    std::sort(out.begin(), out.end(), [](const std::string& a, const std::string& b) {
      return std::find(order.begin(), order.end(), a) < std::find(order.begin(), order.end(), b);
    });
    return out;
  }

 private:
  std::vector<std::pair<std::regex, std::vector<std::string>>> routes_;
};

std::string join(const std::vector<std::string>& items, const char* sep) {
  std::string out;
  for (const auto& item : items) out += (out.empty() ? "" : sep) + item;
  return out;
}

// What the error and exception handlers send when even building a problem document failed (the
// status line still says which error it is).
constexpr const char* kLastResortProblem =
    "{\n  \"type\": \"https://ccmpd.invalid/problems/error\",\n  \"title\": \"Error\",\n"
    "  \"detail\": \"the error response could not be built\"\n}\n";

}  // namespace

std::string response_body(const json& body) {
  return body.dump(2, ' ', false, json::error_handler_t::replace) + "\n";
}

bool read_json_body(const httplib::Request& req, httplib::Response& res, json& out) {
  // parse_json_text never throws (a number like 1e999 overflows a double: nlohmann's out_of_range
  // must not become a 500), limits the nesting depth and names the pointer where it stopped.
  auto parsed = parse_json_text(req.body);
  if (!parsed) {
    const Error& e = parsed.errors().front();
    // Its syntax errors start "not valid JSON"; anything else it refuses is well-formed JSON
    // beyond a limit (nesting depth).
    if (e.reason.rfind("not valid JSON", 0) == 0)
      send_problem(res, req, 400, "Malformed JSON", "the request body is not valid JSON: " + e.reason, {{e.pointer, e.reason}});
    else
      send_problem(res, req, 422, "Unprocessable JSON", "the request body is refused: " + e.reason, {{e.pointer, e.reason}});
    return false;
  }
  out = std::move(*parsed);
  return true;
}

json problem(int status, const std::string& title, const std::string& detail, const std::vector<Error>& errors,
             const std::string& instance) {
  json p;
  p["type"] = "https://ccmpd.invalid/problems/" + slug(status);
  p["title"] = title;
  p["status"] = status;
  p["detail"] = detail;
  if (!instance.empty()) p["instance"] = instance;
  if (!errors.empty()) {
    json list = json::array();
    for (const auto& e : errors) list.push_back({{"pointer", e.pointer}, {"detail", e.reason}});
    p["errors"] = list;
    p["pointer"] = errors.front().pointer;
  }
  return p;
}

struct HttpService::Impl {
  Store& store;
  HttpConfig config;
  std::function<void()> on_submit;
  int workers;
  httplib::Server server;
  AllowedMethods allowed{openapi_text()};
  int listen_fd = -1;  // the listening socket, seen by the socket-options callback before bind
  std::mutex probe_mutex;         // held by the one request that probes
  std::mutex probe_result_mutex;  // guards probed, last_probe, last_failure
  bool probed = false;
  std::chrono::steady_clock::time_point last_probe;
  std::string last_failure;
  int port = -1;
  AnswerCache answers;
  std::unique_ptr<ConnectionPool> pool;  // the connection threads, shared by every accepting loop

  /// What each accepting loop gets as its task queue: the shared pool, which outlives the loops
  /// (listen() shuts it down once all of them have ended).
  struct SharedQueue : httplib::TaskQueue {
    ConnectionPool& pool;
    explicit SharedQueue(ConnectionPool& p) : pool(p) {}
    void enqueue(std::function<void()> fn) override { pool.enqueue(std::move(fn)); }
    void shutdown() override {}
  };

  Impl(Store& s, HttpConfig c, std::function<void()> notify, int n)
      : store(s), config(std::move(c)), on_submit(std::move(notify)), workers(n) {}

  static void send_json(httplib::Response& res, int status, const json& body) {
    res.status = status;
    res.set_content(response_body(body), "application/json");
  }

  bool authorised(const httplib::Request& req) const {
    if (config.token.empty()) return true;
    const std::string header = req.get_header_value("Authorization");
    const std::string expected = "Bearer " + config.token;
    return header.size() == expected.size() && CRYPTO_memcmp(header.data(), expected.data(), header.size()) == 0;
  }

  /// Runs before any body is read: refuses what cpp-httplib 0.11.4 would read unbounded.
  httplib::Server::HandlerResponse pre_route(const httplib::Request& req, httplib::Response& res) {
    if (const auto why = unusable_text(req)) {
      res.set_header("Connection", "close");  // a body, if any, is left unread
      send_problem(res, req, 400, "Bad Request", *why);
      return httplib::Server::HandlerResponse::Handled;
    }
    if (req.has_header("Transfer-Encoding")) {
      res.set_header("Connection", "close");
      send_problem(res, req, 411, "Length Required",
                   "request bodies must be sent with Content-Length; Transfer-Encoding (chunked) is refused");
      return httplib::Server::HandlerResponse::Handled;
    }
    if (req.has_header("Content-Encoding")) {
      res.set_header("Connection", "close");
      send_problem(res, req, 415, "Unsupported Media Type", "compressed request bodies (Content-Encoding) are refused");
      return httplib::Server::HandlerResponse::Handled;
    }
    if (req.has_header("Content-Length")) {
      const std::string len = req.get_header_value("Content-Length");
      char* end = nullptr;
      const unsigned long long n = std::strtoull(len.c_str(), &end, 10);
      if (end == len.c_str() || *end != '\0' || n > config.max_body) {
        res.set_header("Connection", "close");
        send_problem(res, req, 413, "Payload Too Large",
                     "request bodies are limited to " + std::to_string(config.max_body) + " bytes");
        return httplib::Server::HandlerResponse::Handled;
      }
    }
    if (req.method != "GET" && req.method != "HEAD" && !authorised(req)) {
      res.set_header("WWW-Authenticate", "Bearer realm=\"ccmpd\"");
      res.set_header("Connection", "close");
      send_problem(res, req, 401, "Unauthorized", "this endpoint needs an Authorization: Bearer token");
      return httplib::Server::HandlerResponse::Handled;
    }
    // The cancel and retry endpoints take no body; `curl -X POST URL` sends no Content-Length, which
    // cpp-httplib would refuse (400) when it tries to read a body, so they are answered here.
    if (req.method == "POST" && !req.has_header("Content-Length")) {
      static const std::regex job_cancel(R"(/v1/jobs/([^/]+)/cancel)"), study_cancel(R"(/v1/studies/([^/]+)/cancel)"),
          study_retry(R"(/v1/studies/([^/]+)/retry)");
      std::smatch m;
      try {
        if (std::regex_match(req.path, m, job_cancel)) { cancel_job(req, res, m[1]); return httplib::Server::HandlerResponse::Handled; }
        if (std::regex_match(req.path, m, study_cancel)) { cancel_study(req, res, m[1]); return httplib::Server::HandlerResponse::Handled; }
        if (std::regex_match(req.path, m, study_retry)) { retry_study(req, res, m[1]); return httplib::Server::HandlerResponse::Handled; }
      } catch (const std::exception& e) {
        send_problem(res, req, 503, "Store Unavailable", e.what());
        return httplib::Server::HandlerResponse::Handled;
      }
    }
    // Without Content-Length (and without Transfer-Encoding, refused above) cpp-httplib 0.11.4 reads
    // a request body until the peer closes, with no size limit: refuse it as well.
    if ((req.method == "POST" || req.method == "PUT" || req.method == "PATCH") && !req.has_header("Content-Length")) {
      res.set_header("Connection", "close");
      send_problem(res, req, 411, "Length Required", "request bodies must be sent with Content-Length (Content-Length: 0 for none)");
      return httplib::Server::HandlerResponse::Handled;
    }
    return httplib::Server::HandlerResponse::Unhandled;
  }

  static bool flag(const httplib::Request& req, const char* name) {
    if (!req.has_param(name)) return false;
    const std::string v = req.get_param_value(name);
    return v.empty() || v == "true" || v == "1" || v == "yes";
  }

  json job_view(const JobRow& j, bool with_result) {
    json v;
    v["id"] = job_ref(j.id);
    v["status"] = to_string(j.status);
    v["progress"] = j.progress;
    v["stage"] = j.stage;
    v["scene"] = j.scene;
    v["spec_sha256"] = j.spec_hash;
    v["attempts"] = j.attempts;
    v["created_at"] = j.created_at;
    if (j.started_at > 0) v["started_at"] = j.started_at;
    if (j.finished_at > 0) v["finished_at"] = j.finished_at;
    if (!j.error.empty()) v["error"] = j.error;
    v["links"] = {{"self", "/v1/jobs/" + job_ref(j.id)}, {"history", "/v1/jobs/" + job_ref(j.id) + "/history"}};
    if (j.status == JobStatus::succeeded) {
      v["links"]["result_h5"] = "/v1/jobs/" + job_ref(j.id) + "/result.h5";
      v["links"]["fields"] = "/v1/jobs/" + job_ref(j.id) + "/fields";
      if (auto r = store.result(j.id)) {
        // Results stored before the summary had e_r_schemes or e_r_after_cracking get them from
        // their history here.
        json summary = r->summary;
        if (!summary.contains("e_r_schemes") && r->result.is_object() && r->result.contains("history"))
          if (json schemes = scheme_e_r(r->result["history"]); !schemes.is_null()) summary["e_r_schemes"] = std::move(schemes);
        if (!summary.contains("e_r_after_cracking") && r->result.is_object())
          if (json figures = crack_figures(r->result); figures.is_object()) summary["e_r_after_cracking"] = std::move(figures);
        if (with_result) v["result"] = r->result;
        v["summary"] = std::move(summary);
        v["run"] = {{"wall_s", r->stats.wall_s}, {"cpu_s", r->stats.cpu_s}, {"max_rss_kb", r->stats.max_rss_kb}};
      }
    }
    return v;
  }

  std::optional<JobRow> find_job(const httplib::Request& req, httplib::Response& res) {
    const auto id = parse_ref(req.matches[1], 'j');
    std::optional<JobRow> job;
    if (id > 0) job = store.job(id);
    if (!job) send_problem(res, req, 404, "Not Found", "no job " + std::string(req.matches[1]));
    return job;
  }

  std::optional<StudyRow> find_study(const httplib::Request& req, httplib::Response& res) {
    const auto id = parse_ref(req.matches[1], 's');
    std::optional<StudyRow> study;
    if (id > 0) study = store.study(id);
    if (!study) send_problem(res, req, 404, "Not Found", "no study " + std::string(req.matches[1]));
    return study;
  }

  void cancel_job(const httplib::Request& req, httplib::Response& res, const std::string& ref) {
    const auto id = parse_ref(ref, 'j');
    const auto outcome = id > 0 ? store.cancel_job(id) : CancelResult::not_found;
    if (outcome == CancelResult::not_found) return send_problem(res, req, 404, "Not Found", "no job " + ref);
    auto job = store.job(id);
    if (outcome == CancelResult::already_final)
      return send_problem(res, req, 409, "Conflict", "job " + job_ref(id) + " is already " + to_string(job->status));
    send_json(res, 200, {{"id", job_ref(id)}, {"status", to_string(job->status)}});
  }

  void cancel_study(const httplib::Request& req, httplib::Response& res, const std::string& ref) {
    const auto id = parse_ref(ref, 's');
    std::optional<StudyRow> study;
    if (id > 0) study = store.study(id);
    if (!study) return send_problem(res, req, 404, "Not Found", "no study " + ref);
    int kept = 0;
    const int n = store.cancel_study(study->id, &kept);
    send_json(res, 200, {{"id", study_ref(study->id)}, {"cancelled_jobs", n}, {"shared_jobs_kept", kept},
                         {"counts", store.study_counts(study->id)}});
  }

  void retry_study(const httplib::Request& req, httplib::Response& res, const std::string& ref) {
    const auto id = parse_ref(ref, 's');
    std::optional<StudyRow> study;
    if (id > 0) study = store.study(id);
    if (!study) return send_problem(res, req, 404, "Not Found", "no study " + ref);
    const int n = store.retry_failed_points(study->id, config.max_attempts);
    if (n > 0 && on_submit) on_submit();
    send_json(res, 200, {{"id", study_ref(study->id)}, {"retried_points", n}, {"counts", store.study_counts(study->id)}});
  }

  /// Whether the store and the data directory take writes ("" when they do), probed at most every
  /// health_probe_s seconds: a health poller must not become a write load.
  /// One request probes; the others meanwhile answer from the last probe (a probe's commit waits
  /// for its fsync, behind whatever the job children are writing) rather than queue behind it.
  std::string write_failure() {
    const auto period = std::chrono::duration<double>(config.health_probe_s);
    {
      std::lock_guard lock(probe_result_mutex);
      if (probed && std::chrono::steady_clock::now() - last_probe < period) return last_failure;
    }
    std::unique_lock probing(probe_mutex, std::try_to_lock);
    if (!probing) {
      std::unique_lock lock(probe_result_mutex);
      if (probed) return last_failure;
      lock.unlock();
      probing.lock();  // the first probe: nothing to answer from yet
    }
    const auto now = std::chrono::steady_clock::now();
    {
      std::lock_guard lock(probe_result_mutex);
      if (probed && now - last_probe < period) return last_failure;  // probed while this one waited
    }
    std::string why = store.write_probe();
    if (why.empty() && !config.db_path.empty()) {
      const auto slash = config.db_path.rfind('/');
      const std::string dir = slash == std::string::npos ? "." : config.db_path.substr(0, slash);
      if (auto file = write_probe(dir + "/.health-probe"); !file.empty()) why = "the data directory cannot be written: " + file;
    }
    std::lock_guard lock(probe_result_mutex);
    probed = true;
    last_probe = now;
    last_failure = why;
    return why;
  }

  /// The cache key of a GET: its path and its query, parameter by parameter.
  static std::string answer_key(const httplib::Request& req) {
    std::string key = req.path;
    key += '?';
    for (const auto& [name, value] : req.params) {
      key += name;
      key += '=';
      key += value;
      key += '&';
    }
    return key;
  }

  /// A GET route whose answers are a function of the store and the request's path and query only:
  /// its 200 answers are kept until the store changes, and built once when many ask at once
  /// (AnswerCache). The store's version is read before the handler runs, so an answer built
  /// across a commit is already stale when kept.
  void get_from_store(const std::string& pattern, httplib::Server::Handler handler) {
    server.Get(pattern, [this, handler = std::move(handler)](const httplib::Request& req, httplib::Response& res) {
      const std::optional<std::uint64_t> version = store.data_version();
      if (!version) return handler(req, res);
      const auto kept = answers.find_or_build(answer_key(req), *version, [&]() -> std::optional<KeptAnswer> {
        const httplib::Headers before = res.headers;
        handler(req, res);
        if (res.status != 200) return std::nullopt;
        KeptAnswer answer{res.status, res.body, {}};
        for (const auto& [name, value] : res.headers)
          if (before.find(name) == before.end()) answer.headers.emplace_back(name, value);
        return answer;
      });
      if (!kept) return;  // built here: res holds the answer
      res.status = kept->status;
      for (const auto& [name, value] : kept->headers) res.set_header(name, value);
      res.body = kept->body;
    });
  }

  void routes() {
    using httplib::Request;
    using httplib::Response;

    server.Get("/v1/health", [this](const Request& req, Response& res) {
      if (!store.healthy()) return send_problem(res, req, 503, "Store Unavailable", "the job store cannot be reached");
      if (const std::string why = write_failure(); !why.empty())
        return send_json(res, 503, {{"status", "degraded"}, {"store", "read-only"}, {"detail", why}, {"code_version", code_version()},
                                    {"workers", workers}});
      const AnswerCache::Counts kept = answers.counts();
      send_json(res, 200, {{"status", "ok"}, {"store", "writable"}, {"code_version", code_version()}, {"workers", workers},
                           {"answer_cache", {{"hits", kept.hits}, {"misses", kept.misses}, {"waits", kept.waits}, {"answers", kept.answers}, {"bytes", kept.bytes}}}});
    });

    server.Get("/v1/schemas/spec", [](const Request&, Response& res) {
      res.status = 200;
      res.set_content(response_body(spec_schema()), "application/schema+json");
    });

    server.Get("/v1/openapi.json", [](const Request&, Response& res) {
      res.status = 200;
      res.set_content(openapi_text(), "application/json");
    });

    server.Post("/v1/jobs", [this](const Request& req, Response& res) {
      json body;
      if (!read_json_body(req, res, body)) return;
      auto submitted = submit_job(store, body, flag(req, "force"), config.max_attempts);
      if (!submitted) {
        const int status = http_status(submitted.errors().front().kind);
        return send_problem(res, req, status, status == 422 ? "Invalid Spec" : "Internal Error", format_errors(submitted.errors()),
                            submitted.errors());
      }
      if (!submitted->existing && on_submit) on_submit();
      const std::string ref = job_ref(submitted->id);
      res.set_header("Location", "/v1/jobs/" + ref);
      send_json(res, 202, {{"id", ref}, {"status", submitted->status}, {"existing", submitted->existing}});
    });

    get_from_store("/v1/jobs", [this](const Request& req, Response& res) {
      JobFilter f;
      if (req.has_param("status")) {
        f.status = parse_job_status(req.get_param_value("status"));
        if (!f.status)
          return send_problem(res, req, 400, "Bad Query", "status must be one of queued, running, succeeded, failed, cancelled");
      }
      if (req.has_param("study")) {
        const auto id = parse_ref(req.get_param_value("study"), 's');
        if (id <= 0) return send_problem(res, req, 400, "Bad Query", "study must be a study id such as s1");
        f.study = id;
      }
      if (req.has_param("cursor")) {
        const auto id = parse_ref(req.get_param_value("cursor"), 'j');
        if (id <= 0) return send_problem(res, req, 400, "Bad Query", "cursor must be the next_cursor of a previous page");
        f.after_id = id;
      }
      if (req.has_param("limit")) {
        const auto text = req.get_param_value("limit");
        const auto n = parse_ref(text, 'x');
        if (n < 1 || n > 500) return send_problem(res, req, 400, "Bad Query", "limit must be 1 to 500");
        f.limit = static_cast<int>(n);
      }
      auto rows = store.jobs(f);
      json list = json::array();
      for (const auto& j : rows) list.push_back(job_view(j, false));
      json body = {{"jobs", list}};
      body["next_cursor"] = static_cast<int>(rows.size()) == f.limit ? json(job_ref(rows.back().id)) : json();
      send_json(res, 200, body);
    });

    get_from_store(R"(/v1/jobs/([^/]+))", [this](const Request& req, Response& res) {
      if (auto job = find_job(req, res)) send_json(res, 200, job_view(*job, true));
    });

    get_from_store(R"(/v1/jobs/([^/]+)/history)", [this](const Request& req, Response& res) {
      if (auto job = find_job(req, res)) {
        send_json(res, 200, {{"id", job_ref(job->id)}, {"status", to_string(job->status)}, {"history", store.history(job->id)},
                             {"attempts", store.attempts(job->id)}});
      }
    });

    server.Get(R"(/v1/jobs/([^/]+)/result\.h5)", [this](const Request& req, Response& res) {
      auto job = find_job(req, res);
      if (!job) return;
      auto result = store.result(job->id);
      if (!result)
        return send_problem(res, req, 404, "Not Found", "job " + job_ref(job->id) + " has no result (status " + to_string(job->status) + ")");
      auto bytes = read_file(result->h5_path);
      if (!bytes) return send_problem(res, req, 500, "Result File Missing", "cannot read " + result->h5_path);
      res.status = 200;
      res.set_header("Content-Disposition", "attachment; filename=\"" + job_ref(job->id) + ".h5\"");
      res.set_content(std::move(*bytes), "application/x-hdf5");
    });

    server.Post(R"(/v1/jobs/([^/]+)/cancel)", [this](const Request& req, Response& res) { cancel_job(req, res, req.matches[1]); });

    server.Post("/v1/studies", [this](const Request& req, Response& res) {
      json body;
      if (!read_json_body(req, res, body)) return;
      auto submitted = submit_study(store, body, flag(req, "force"), config.max_attempts);
      if (!submitted) {
        const int status = http_status(submitted.errors().front().kind);
        return send_problem(res, req, status, status == 422 ? "Invalid Study" : "Internal Error", format_errors(submitted.errors()),
                            submitted.errors());
      }
      if (on_submit) on_submit();
      const std::string ref = study_ref(submitted->id);
      res.set_header("Location", "/v1/studies/" + ref);
      send_json(res, 202, {{"id", ref}, {"status", "submitted"}, {"points", submitted->points}, {"existing", submitted->existing}});
    });

    get_from_store(R"(/v1/studies/([^/]+))", [this](const Request& req, Response& res) {
      auto study = find_study(req, res);
      if (!study) return;
      // ?offset=&limit= page the points; counts and done are always the whole study's.
      std::int64_t offset = 0, limit = -1;
      if (req.has_param("offset")) {
        offset = parse_ref(req.get_param_value("offset"), 'x');
        if (offset < 0 || (offset == 0 && req.get_param_value("offset") != "0"))
          return send_problem(res, req, 400, "Bad Query", "offset must be a whole number, 0 or more", {{"/offset", "not a whole number"}});
      }
      if (req.has_param("limit")) {
        limit = parse_ref(req.get_param_value("limit"), 'x');
        if (limit < 1 || limit > 10000)
          return send_problem(res, req, 400, "Bad Query", "limit must be 1 to 10000", {{"/limit", "out of range"}});
      }
      const auto points = store.study_points(study->id, offset, limit, Store::ResultDetail::summary);
      const StatusCounts counts = store.study_counts(study->id);
      int total = 0;
      for (const auto& [name, n] : counts) total += n;
      json list = json::array();
      for (const auto& p : points) {
        json v = {{"point", p.point}, {"values", p.values}, {"job", job_ref(p.job.id)}, {"status", to_string(p.job.status)},
                  {"progress", p.job.progress}};
        if (p.result) {
          v["e_r"] = p.result->summary.contains("e_r") ? p.result->summary["e_r"] : json();
          if (p.result->summary.contains("e_r_schemes")) v["e_r_schemes"] = p.result->summary["e_r_schemes"];
          v["wall_s"] = p.result->stats.wall_s;
          v["cpu_s"] = p.result->stats.cpu_s;
          v["max_rss_kb"] = p.result->stats.max_rss_kb;
        }
        if (!p.job.error.empty()) v["error"] = p.job.error;
        list.push_back(v);
      }
      const bool done = all_final(counts);
      json body = {{"id", study_ref(study->id)}, {"name", study_text(study->doc, "name")}, {"mode", study->mode},
                   {"counts", counts}, {"done", done}, {"total_points", total}, {"points", list},
                   {"links", {{"report", "/v1/studies/" + study_ref(study->id) + "/report"}}}};
      if (limit >= 0 || offset > 0) {
        body["offset"] = offset;
        body["limit"] = limit;
        const std::int64_t next = offset + static_cast<std::int64_t>(list.size());
        body["next_offset"] = limit >= 0 && next < total ? json(next) : json();
      }
      send_json(res, 200, body);
    });

    get_from_store(R"(/v1/studies/([^/]+)/report)", [this](const Request& req, Response& res) {
      auto study = find_study(req, res);
      if (!study) return;
      // The query first: a bad one costs nothing (an error answer is never kept, so each one would
      // build the whole report again, one after the other for identical requests).
      const std::string format = req.has_param("format") ? req.get_param_value("format") : "json";
      if (format != "csv" && format != "json") {
        send_problem(res, req, 400, "Bad Query", "format must be json or csv");
        return;
      }
      const json report = study_report(*study, store.study_points(study->id));
      if (format == "csv") {
        res.status = 200;
        res.set_content(report_csv(report), "text/csv; charset=utf-8");
      } else {
        send_json(res, 200, report);
      }
    });

    server.Post(R"(/v1/studies/([^/]+)/cancel)", [this](const Request& req, Response& res) { cancel_study(req, res, req.matches[1]); });
    server.Post(R"(/v1/studies/([^/]+)/retry)", [this](const Request& req, Response& res) { retry_study(req, res, req.matches[1]); });

    // Snapshot and node fields of a job's stored result.h5 (http/field_routes.hpp).
    register_field_routes(server, store);

    // The dashboard: web-static/ at `/`, GET /v1/studies, /v1/examples, /v1/jobs/{id}/nodes.
    register_web_routes(server, store, [this](const std::string& pattern, std::function<void(const httplib::Request&, httplib::Response&)> handler) {
      get_from_store(pattern, std::move(handler));
    });
  }

  void install() {
    server.set_payload_max_length(config.max_body);
    // A pool sized for pollers: every open connection (keep-alive included) holds a thread while it
    // is read, so slow or idle clients must not be able to take them all from /v1/health.
    server.new_task_queue = [this] { return new SharedQueue(*pool); };
    const auto seconds = [](double s, auto&& set) {
      const double t = std::max(0.001, s);
      set(static_cast<time_t>(t), static_cast<time_t>((t - std::floor(t)) * 1e6));
    };
    seconds(config.read_timeout_s, [this](time_t s, time_t us) { server.set_read_timeout(s, us); });
    seconds(config.write_timeout_s, [this](time_t s, time_t us) { server.set_write_timeout(s, us); });
    server.set_keep_alive_timeout(std::max(1, config.keep_alive_timeout_s));
    server.set_keep_alive_max_count(static_cast<std::size_t>(std::max(1, config.keep_alive_max)));
    // cpp-httplib's own options set SO_REUSEPORT (a second server on the same port would share it,
    // silently) and its listen backlog is 5 (a burst of new connections beyond it waits for a SYN
    // retransmit, about 1 s): SO_REUSEADDR only, and the backlog is raised after bind.
    // TCP_NODELAY on the listening socket is inherited by every accepted one (Linux): cpp-httplib
    // writes the headers and the body of an answer in two sends, and with Nagle the body waited for
    // the client's delayed ACK of the headers, 40 ms on every small answer to a keep-alive client.
    server.set_socket_options([this](socket_t fd) {
      int yes = 1;
      ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
      ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &yes, sizeof yes);
      listen_fd = fd;
    });
    server.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) { return pre_route(req, res); });
    // cpp-httplib calls both handlers outside its own try blocks: an exception escaping either
    // ends the process, so neither may throw.
    server.set_error_handler([this](const httplib::Request& req, httplib::Response& res) {
      try {
        if (!res.body.empty()) return;
        if (res.status == 404) {
          // A documented path asked with a method it does not have: 405 naming the ones it has.
          const auto methods = allowed.of(req.path);
          if (!methods.empty()) {
            res.status = 405;
            res.set_header("Allow", join(methods, ", "));
            res.set_content(response_body(problem(405, "Method Not Allowed",
                                                  req.method + " is not allowed on " + req.path + "; allowed: " + join(methods, ", "),
                                                  {}, req.path)),
                            kProblemType);
            return;
          }
        }
        const std::string title = res.status == 400 ? "Bad Request" : res.status == 404 ? "Not Found"
                                  : res.status == 405 ? "Method Not Allowed" : res.status == 413 ? "Payload Too Large"
                                  : res.status == 414 ? "URI Too Long" : "Error";
        const std::string detail = res.status == 404 ? "no such resource: " + req.method + " " + req.path
                                                     : "the request could not be processed: " + req.method + " " + req.path;
        res.set_content(response_body(problem(res.status, title, detail, {}, req.path)), kProblemType);
      } catch (...) {
        res.set_content(kLastResortProblem, kProblemType);
      }
    });
    server.set_exception_handler([](const httplib::Request& req, httplib::Response& res, std::exception_ptr ep) {
      try {
        std::string what = "unknown error";
        try {
          if (ep) std::rethrow_exception(ep);
        } catch (const std::exception& e) {
          what = e.what();
        } catch (...) {
        }
        const bool store_error = what.rfind("sqlite:", 0) == 0;
        res.status = store_error ? 503 : 500;
        std::fprintf(stderr, "ccmpd: serve: %d %s %s: %s\n", res.status, printable(req.method, 16).c_str(), printable(req.path).c_str(),
                     printable(what).c_str());
        res.set_content(response_body(problem(res.status, store_error ? "Store Unavailable" : "Internal Error", what, {}, req.path)),
                        kProblemType);
      } catch (...) {
        res.status = 500;
        res.set_content(kLastResortProblem, kProblemType);
      }
    });
    routes();
    register_comparison_routes(server, store, config.db_path);  // baselines and comparisons
  }
};

HttpService::HttpService(Store& store, HttpConfig config, std::function<void()> on_submit, int worker_count)
    : impl_(std::make_unique<Impl>(store, std::move(config), std::move(on_submit), worker_count)) {
  impl_->install();
}

HttpService::~HttpService() { stop(); }

int HttpService::bind() {
  if (impl_->config.port == 0) impl_->port = impl_->server.bind_to_any_port(impl_->config.bind);
  else impl_->port = impl_->server.bind_to_port(impl_->config.bind, impl_->config.port) ? impl_->config.port : -1;
  // listen() again on a listening socket sets its backlog (Linux).
  if (impl_->port > 0 && impl_->listen_fd >= 0) ::listen(impl_->listen_fd, std::max(5, impl_->config.listen_backlog));
  return impl_->port;
}

bool HttpService::listen() {
  auto& impl = *impl_;
  impl.pool = std::make_unique<ConnectionPool>(static_cast<std::size_t>(std::max(1, impl.config.threads)));
  // More than one thread accepts: a new connection waits for an accepting thread, and a single one
  // that is not scheduled held every connection queued behind it. The kernel hands each connection
  // to the next acceptor waiting in accept(). (The 100 ms stalls first put down to the scheduler
  // were the accepting thread waiting inside pthread_cond_signal: see connection_pool.hpp.)
  const int loops = std::max(1, impl.config.accept_threads);
  std::vector<char> ended_ok(static_cast<std::size_t>(loops), 0);
  std::vector<std::thread> others;
  for (int i = 1; i < loops; ++i)
    others.emplace_back([&impl, &ended_ok, i] { ended_ok[static_cast<std::size_t>(i)] = impl.server.listen_after_bind(); });
  ended_ok[0] = impl.server.listen_after_bind();
  for (auto& t : others) t.join();
  impl.pool->shutdown();
  impl.pool.reset();
  return std::all_of(ended_ok.begin(), ended_ok.end(), [](char ok) { return ok != 0; });
}

void HttpService::stop() {
  if (impl_ && impl_->server.is_running()) impl_->server.stop();
}

}  // namespace ccmpd::server
