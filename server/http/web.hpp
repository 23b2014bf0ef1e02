#pragma once
// The dashboard: the static files of web-static/ at `/`, and the few endpoints it needs
// beyond the study service's: GET /v1/studies (list with counts and progress), GET /v1/examples
// (the specs and studies of jobs/), GET /v1/jobs/{id}/spec (the resolved spec), GET
// /v1/jobs/{id}/nodes (node coordinates, reactions and, for plate2d, the out-of-balance map b from
// the job's HDF5 file).
#include <functional>
#include <string>

namespace httplib {
class Server;
struct Request;
struct Response;
}  // namespace httplib

namespace ccmpd::server {

class Store;

/// get_from_store registers a GET whose answers depend on the store only (kept until it changes:
/// HttpService's AnswerCache); the other routes are registered on server directly.
using StoreGet =
    std::function<void(const std::string& pattern, std::function<void(const httplib::Request&, httplib::Response&)> handler)>;
void register_web_routes(httplib::Server& server, Store& store, const StoreGet& get_from_store);

}  // namespace ccmpd::server
