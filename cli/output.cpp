#include "output.hpp"

#include <filesystem>

#include "core/atomic_file.hpp"
#include "io/csv_text.hpp"
#include "io/result_file.hpp"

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
  return io::reactions_csv(result.coordinates, result.node_kind, result.reactions, dim);
}

std::string out_of_balance_csv(const Result& result, int dim) {
  return io::out_of_balance_csv(result.coordinates, result.node_kind, result.node_out_of_balance, dim);
}

Outcome<bool> write_outputs(Disk& disk, const std::string& dir, const Result& result, const Spec& spec, const OutputOptions& options) {
  std::string err;
  if (!disk.make_dirs(dir, err)) return Error{"", err, ErrorKind::io};
  nlohmann::json resolved;
  resolved["spec"] = spec.doc;
  resolved["spec_sha256"] = spec_hash(spec);
  resolved["code_version"] = code_version();
  if (!disk.write_file(dir + "/spec.resolved.json", resolved.dump(2) + "\n", err)) return Error{"", err, ErrorKind::io};
  // The result file of every scene, and its XDMF sidecar (io/result_file.hpp).
  if (auto h5 = io::write_result_file(dir + "/result.h5", result, spec); !h5) return h5.errors();
  if (options.csv) {
    const int dim = result.node_kind.empty() ? spec.dim : static_cast<int>(result.coordinates.size() / result.node_kind.size());
    if (!result.node_kind.empty() && !disk.write_file(dir + "/reactions.csv", reactions_csv(result, dim), err))
      return Error{"", err, ErrorKind::io};
    if (!result.node_out_of_balance.empty() && !disk.write_file(dir + "/out_of_balance.csv", out_of_balance_csv(result, dim), err))
      return Error{"", err, ErrorKind::io};
  }
  // result.json last: its presence marks a complete output directory.
  if (!disk.write_file(dir + "/result.json", to_json(result, spec).dump(2) + "\n", err)) return Error{"", err, ErrorKind::io};
  return true;
}

}  // namespace ccmpd::cli
