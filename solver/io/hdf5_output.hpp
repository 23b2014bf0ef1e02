#pragma once
// The HDF5 run file of a stepped (crack) run and its XDMF sidecar (ParaView: open run.xdmf).
//   /spec                      resolved spec (JSON text, attribute "sha256")
//   /code_version              string
//   /history/<key>             one dataset per numeric history key, one entry per step
//                              (objects flattened: e_r/scheme1 -> e_r_scheme1; arrays -> steps x k)
// The dimension follows the result: 2D (coordinates 2 per node) or 3D (coordinates 3 per node).
//   /mesh/coordinates          nodes x 2 (2D) | nodes x 3 (3D)
//   /mesh/cells                cells x 4 (quadrilaterals) | cells x 8 (hexahedra, VTK/XDMF order:
//                              bottom face counter-clockwise, then the top face), node indices
//   /steps/<NNNNNN>/displacement  nodes x 3 (2D: z = 0, so that ParaView sees a vector)
//   /steps/<NNNNNN>/damage, node_type, D2   nodes
#include <string>

#include "core/error.hpp"
#include "spec/result.hpp"
#include "spec/spec.hpp"

namespace ccmpd {

/// Writes dir/run.h5 and dir/run.xdmf (each written to a temporary name, fsynced and renamed: write_file_atomic, commit_file).
Outcome<bool> write_run_hdf5(const std::string& dir, const Result& result, const Spec& spec);

/// Reads a double dataset back (e.g. "/history/e_r_scheme1"), flattened row-major, with its shape.
Outcome<std::vector<double>> read_hdf5_doubles(const std::string& file, const std::string& dataset, std::vector<std::size_t>* shape = nullptr);

/// The XDMF document for the snapshots of `result`, pointing into `h5_name`: TopologyType
/// Quadrilateral / GeometryType XY in 2D, Hexahedron / XYZ in 3D.
std::string run_xdmf(const Result& result, const std::string& h5_name);

}  // namespace ccmpd
