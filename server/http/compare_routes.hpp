#pragma once
// HTTP routes of baselines and comparisons, installed by http.cpp next to the study
// service's own routes:
//   POST /v1/baselines {"name", "study" | "studies", "description"?, "replace"?}   201
//   GET  /v1/baselines, GET /v1/baselines/{name}, DELETE /v1/baselines/{name}
//   POST /v1/comparisons {"baseline", "candidate", "tolerances"?}                  201
//   GET  /v1/comparisons, GET /v1/comparisons/{id}[?format=html]
//   GET  /v1/studies/{id}/snapshot (the frozen form a baseline keeps)
// The baselines live in the service's SQLite database (db_path), over a connection of their own.
#include <string>

namespace httplib {
class Server;
}

namespace ccmpd::server {

class Store;

void register_comparison_routes(httplib::Server& server, Store& store, const std::string& db_path);

}  // namespace ccmpd::server
