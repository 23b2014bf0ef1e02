#pragma once
// The one result file of a run, for every scene (1D, 2D, 3D): `result.h5` plus its XDMF sidecar
// `result.xdmf` (ParaView: open the .xdmf; written for every scene: a Temporal collection over the
// snapshot steps on /mesh/cells, or, for a scene without snapshots, one grid of the node fields on
// a Polyvertex topology). Written by the engine (`ccmpd run --out DIR`), adopted
// as it is by the service (the worker and the Slurm task move it into the data directory and add
// the attempt's attributes), read by the field endpoints, `ccmpd export` and the tests.
//
// Layout, format "ccmpd-result/2" (docs/result_file.md is the long form):
//   /                      attributes: format, scene, dim (1|2|3), spec_sha256, code_version;
//                          added by the service: job_id, attempt
//   /spec                  string: the resolved spec (JSON)
//   /result                string: the result document `ccmpd run` prints (JSON)
//   /summary/              e_r, sum_F, sum_abs_F, F_analytical (per component; where present);
//                          attributes nodes, pd_nodes, horizon, m, dx, gamma;
//                          added by the service: wall_s, cpu_s, max_rss_kb
//   /nodes/                coordinates (n x dim), reactions (n x dim, F = K u), kind (n, int32:
//                          0 FEM, 1 PD), out_of_balance (n x dim: the per-node share of sum F,
//                          plate2d; only where the scene has it)
//   /history/              json (string: the per-step records); one float64 dataset per numeric
//                          key (nested keys joined by '.', '/' -> '_'; arrays -> steps x k; a step
//                          without the key holds NaN)
//   /mesh/cells            cells x 4 (quadrilaterals) | cells x 8 (hexahedra, VTK order), int64
//                          node indices; where the scene has cells
//   /mesh/vertices         int32 0..n-1, scenes without cells: the XDMF Polyvertex connectivity
//   /mesh/zeros            n zeros, 1D only: the Y and Z of the XDMF geometry (X_Y_Z)
//   /steps/<NNNNNN>/       one group per snapshot step (zero-padded to 6 digits), attributes step
//                          (int64) and load; datasets displacement (n x 3; 2D: u_z = 0), damage (n),
//                          node_type (n: the run's typing, 0 FEM / 1 PD), node_type_scheme2 (n,
//                          where scheme 2 ran), D2 (n: D^2(u), (90)); chunked + shuffle + deflate
//                          (level 1; /nodes too, /mesh contiguous); the chunks are deflated on all
//                          threads
#include <nlohmann/json.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "spec/result.hpp"
#include "spec/spec.hpp"

namespace ccmpd::io {

inline constexpr const char* result_format = "ccmpd-result/2";

/// Writes `path` (a temporary name, fsynced and renamed: commit_file) and, where the result has
/// snapshots, the XDMF sidecar next to it (same stem, ".xdmf"). All or nothing per file.
Outcome<bool> write_result_file(const std::string& path, const Result& result, const Spec& spec);

/// The storage choices of write_result_file (its defaults; bench/bench_result_file.cpp measures others).
struct WriteOptions {
  int snapshot_deflate = 1;  // /steps/*: chunked + shuffle + deflate at this level (0: contiguous)
  int node_deflate = 1;      // /nodes/*: the same (0: contiguous, uncompressed)
};
Outcome<bool> write_result_file(const std::string& path, const Result& result, const Spec& spec, const WriteOptions& options);

/// The XDMF sidecar of `result` for the HDF5 file named `h5_name` (relative to the .xdmf). It names
/// only datasets write_result_file writes for the same result.
std::string result_xdmf(const Result& result, const Spec& spec, const std::string& h5_name);

/// One dataset by its HDF5 path (e.g. "/history/e_r.scheme1"), converted to double, flattened
/// row-major, with its shape. A missing dataset is ErrorKind::invalid_spec, an unreadable file io.
Outcome<std::vector<double>> read_hdf5_doubles(const std::string& path, const std::string& dataset,
                                               std::vector<std::size_t>* shape = nullptr);

/// What the service adds to an adopted file (opened read-write in place, before it is committed).
struct AttemptAttributes {
  std::int64_t job_id = 0;
  int attempt = 0;
  double wall_s = 0.0;
  double cpu_s = 0.0;
  std::int64_t max_rss_kb = 0;
};
Outcome<bool> add_attempt_attributes(const std::string& path, const AttemptAttributes& attrs);

/// One snapshot step as stored.
struct StepInfo {
  int step = 0;
  double load = 0.0;
  std::vector<std::string> fields;  // e.g. displacement, damage, node_type, node_type_scheme2, D2
};

/// What a file holds, without reading the arrays.
struct FieldIndex {
  std::string format;
  std::string scene;
  int dim = 1;
  std::size_t nodes = 0;
  std::size_t cells = 0;                 // 0 where the file has no /mesh/cells
  std::vector<std::string> node_fields;  // the datasets under /nodes
  std::vector<std::string> history_fields;  // the numeric datasets under /history
  std::vector<StepInfo> steps;
};
Outcome<FieldIndex> read_field_index(const std::string& path);

/// One array: a node field (/nodes/<name>, step empty), a snapshot field (/steps/<step>/<name>),
/// "cells" (/mesh/cells) or a history column ("history/<key>"). Integer datasets are returned as
/// doubles. An unknown name or step is an ErrorKind::invalid_spec error naming it (the server maps
/// it to 404); an unreadable file is ErrorKind::io.
struct Field {
  std::string name;
  std::optional<int> step;
  std::vector<std::size_t> shape;  // rows (x columns)
  std::vector<double> data;        // row-major
};
Outcome<Field> read_field(const std::string& path, const std::string& name, std::optional<int> step = std::nullopt);

/// The root attributes, /spec and /result (parsed), /summary as JSON.
Outcome<nlohmann::json> read_result_document(const std::string& path);

/// CSV exports of a stored file into dir (reactions.csv, out_of_balance.csv where the file has the
/// map); numbers written with std::to_chars (shortest round-trip) into one buffer.
Outcome<std::vector<std::string>> export_csv(const std::string& path, const std::string& dir);

}  // namespace ccmpd::io
