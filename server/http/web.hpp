#pragma once
// The dashboard: the static files of web-static/ at `/`, and the few endpoints it needs
// beyond the study service's: GET /v1/studies (list with counts and progress), GET /v1/examples
// (the specs and studies of jobs/), GET /v1/jobs/{id}/spec (the resolved spec), GET
// /v1/jobs/{id}/nodes (node coordinates, reactions and, for plate2d, the out-of-balance map b from
// the job's HDF5 file).
namespace httplib {
class Server;
}

namespace ccmpd::server {

class Store;

void register_web_routes(httplib::Server& server, Store& store);

}  // namespace ccmpd::server
