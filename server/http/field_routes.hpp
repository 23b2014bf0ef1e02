#pragma once
// The field endpoints: what a job's stored result file (result.h5, format "ccmpd-result/2")
// holds, and one array of it (solver/io/result_file.hpp: read_field_index, read_field).
//   GET /v1/jobs/{id}/fields
//       {"job","format","scene","dim","nodes","cells","node_fields","history_fields",
//        "steps":[{"step","load","fields":[...]}]}
//   GET /v1/jobs/{id}/fields/{name}[?step=K][&max_points=N][&format=json|binary]
//       name: a snapshot field (displacement, damage, node_type, node_type_scheme2, D2; step
//       required), a node field (coordinates, reactions, kind, out_of_balance), "cells"
//       (/mesh/cells, never decimated) or "history/<key>" (a history column).
//       JSON: {"job","name","step","shape":[rows,cols],"total_rows","nodes"?,"data":[...]}
//       binary: application/octet-stream, float64 little-endian row-major; X-Field-Shape: rows,cols,
//       X-Field-Total-Rows, and X-Field-Nodes (the count of rows kept) when decimated.
//   max_points=N keeps at most N rows: rows floor(k * total / N), k = 0..N-1 (decimation_rows),
//   the same rows for every field of the file, so coordinates and a step field pair up.
// Errors (problem+json): no such job 404; the job has not succeeded (no stored file yet) 409; its
// file cannot be read 500; an unknown field or step 404 naming it; a bad step, max_points or
// format 422 naming the parameter.
#include <cstddef>
#include <vector>

namespace httplib {
class Server;
}

namespace ccmpd::server {

class Store;

/// The rows a request for at most max_points of `rows` keeps: all of them when max_points >= rows,
/// else floor(k * rows / max_points) for k = 0 .. max_points - 1 (evenly strided, first row kept).
std::vector<std::size_t> decimation_rows(std::size_t rows, std::size_t max_points);

void register_field_routes(httplib::Server& server, Store& store);

}  // namespace ccmpd::server
