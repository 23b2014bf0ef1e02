#include "output.hpp"

#include <cstdio>
#include <filesystem>
#include <sstream>

#include "core/atomic_file.hpp"
#include "io/hdf5_output.hpp"

namespace ccmpd::cli {

bool RealDisk::write_file(const std::string& path, const std::string& text, std::string& err) {
  auto written = write_file_atomic(path, text);
  if (!written) err = written.errors().front().reason;
  return written.ok();
}

bool RealDisk::make_dirs(const std::string& path, std::string& err) {
  std::error_code ec;
  std::filesystem::create_directories(path, ec);
  if (ec) { err = "cannot create directory " + path + ": " + ec.message(); return false; }
  return true;
}

std::string reactions_csv(const Result& result, int dim) {
  std::ostringstream out;
  out.precision(17);
  const char* axes[] = {"x", "y", "z"};
  const char* forces[] = {"F_x", "F_y", "F_z"};
  out << "node";
  for (int k = 0; k < dim; ++k) out << ',' << axes[k];
  out << ",kind";
  for (int k = 0; k < dim; ++k) out << ',' << (dim == 1 ? "F" : forces[k]);
  out << '\n';
  const auto d = static_cast<std::size_t>(dim);
  const std::size_t n = result.node_kind.size();
  for (std::size_t i = 0; i < n; ++i) {
    out << i;
    for (std::size_t k = 0; k < d; ++k) out << ',' << result.coordinates[i * d + k];
    out << ',' << (result.node_kind[i] == 1 ? "PD" : "FEM");
    for (std::size_t k = 0; k < d; ++k) out << ',' << result.reactions[i * d + k];
    out << '\n';
  }
  return out.str();
}

std::string out_of_balance_csv(const Result& result, int dim) {
  // Only the nodes that carry a share of sum F (the interface band): node, coordinates, kind, B.
  std::ostringstream out;
  out.precision(17);
  const char* axes[] = {"x", "y", "z"};
  out << "node";
  for (int k = 0; k < dim; ++k) out << ',' << axes[k];
  out << ",kind";
  for (int k = 0; k < dim; ++k) out << ",B_" << axes[k];
  out << '\n';
  const auto d = static_cast<std::size_t>(dim);
  for (std::size_t i = 0; i < result.node_kind.size(); ++i) {
    bool any = false;
    for (std::size_t k = 0; k < d; ++k) any = any || result.node_out_of_balance[i * d + k] != 0.0;
    if (!any) continue;
    out << i;
    for (std::size_t k = 0; k < d; ++k) out << ',' << result.coordinates[i * d + k];
    out << ',' << (result.node_kind[i] == 1 ? "PD" : "FEM");
    for (std::size_t k = 0; k < d; ++k) out << ',' << result.node_out_of_balance[i * d + k];
    out << '\n';
  }
  return out.str();
}

Outcome<bool> write_outputs(Disk& disk, const std::string& dir, const Result& result, const Spec& spec) {
  std::string err;
  if (!disk.make_dirs(dir, err)) return Error{"", err, ErrorKind::io};
  nlohmann::json resolved;
  resolved["spec"] = spec.doc;
  resolved["spec_sha256"] = spec_hash(spec);
  resolved["code_version"] = code_version();
  const auto doc = to_json(result, spec);
  if (!disk.write_file(dir + "/spec.resolved.json", resolved.dump(2) + "\n", err)) return Error{"", err, ErrorKind::io};
  if (!result.node_kind.empty() && !disk.write_file(dir + "/reactions.csv", reactions_csv(result, spec.dim), err))
    return Error{"", err, ErrorKind::io};
  if (!result.node_out_of_balance.empty() && !disk.write_file(dir + "/out_of_balance.csv", out_of_balance_csv(result, spec.dim), err))
    return Error{"", err, ErrorKind::io};
  // Stepped (crack) runs: HDF5 run file + XDMF sidecar (solver/hdf5_output.hpp).
  if (!result.snapshots.empty()) {
    auto h5 = write_run_hdf5(dir, result, spec);
    if (!h5) return h5.errors();
  }
  // result.json last: its presence marks a complete output directory.
  if (!disk.write_file(dir + "/result.json", doc.dump(2) + "\n", err)) return Error{"", err, ErrorKind::io};
  return true;
}

}  // namespace ccmpd::cli
