#pragma once
// The HTTP API (cpp-httplib): the endpoints of the spec contract plus job listing, HDF5 download,
// schema, OpenAPI document and study cancel. Errors are RFC 9457 application/problem+json naming
// the JSON Pointer. Request bodies: Content-Length only (chunked -> 411, CVE-2025-46728), no
// Content-Encoding (415), at most max_body bytes (413). With a token, every POST needs
// `Authorization: Bearer TOKEN`.
#include <nlohmann/json.hpp>

#include <cstddef>
#include <functional>
#include <memory>
#include <string>

#include "store/store.hpp"

namespace httplib {
struct Request;
struct Response;
}  // namespace httplib

namespace ccmpd::server {

struct HttpConfig {
  std::string bind = "127.0.0.1";
  int port = 8080;                    // 0: any free port (see HttpService::bind)
  std::size_t max_body = 4u << 20;
  std::string token;                  // empty: no authentication
  std::string db_path;                // the store file, for /v1/baselines and /v1/comparisons (empty: 503)
  // Connections (cpp-httplib 0.11.4 applies the read time-out to every read of the request line,
  // headers and body, not to the whole request; a connection holds one thread while it is read).
  int threads = 64;                   // connection threads (--http-threads); slow clients each hold one
  double read_timeout_s = 5.0;        // a connection that sends nothing for this long is closed
  double write_timeout_s = 5.0;       // a peer that reads nothing for this long is dropped
  int keep_alive_timeout_s = 5;       // an idle keep-alive connection is closed after this (>= 1)
  int keep_alive_max = 100;           // requests per connection; the last answer says Connection: close
  int listen_backlog = 1024;          // connections waiting to be accepted (capped by net.core.somaxconn)
  int accept_threads = 2;             // threads accepting on the one listening socket, sharing the pool
  int max_attempts = 3;               // attempts of a job (lease expiries, killed children, ENOSPC/EIO)
  double health_probe_s = 2.0;        // /v1/health writes to the store (and DIR) at most this often
};

/// Problem document (RFC 9457).
nlohmann::json problem(int status, const std::string& title, const std::string& detail,
                       const std::vector<Error>& errors = {}, const std::string& instance = "");

/// The text of every JSON response: indented, newline-terminated, and invalid UTF-8 in any string
/// (echoed paths, queries, messages) replaced by U+FFFD instead of throwing.
std::string response_body(const nlohmann::json& body);

/// Parses a request body with parse_json_text. On failure answers problem+json (400 when it is not
/// JSON, 422 when it is nested too deeply) naming the pointer, and returns false.
bool read_json_body(const httplib::Request& req, httplib::Response& res, nlohmann::json& out);

class HttpService {
 public:
  /// on_submit wakes the workers; worker_count is reported by /v1/health.
  HttpService(Store& store, HttpConfig config, std::function<void()> on_submit, int worker_count);
  ~HttpService();
  /// Binds the listening socket; returns the port, or -1.
  int bind();
  /// Serves until stop(); false when the socket could not be used.
  bool listen();
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The hand-written OpenAPI 3 document (schemas/openapi.json, embedded at build time).
const char* openapi_text();

}  // namespace ccmpd::server
