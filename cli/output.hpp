#pragma once
// Files written by `ccmpd run --out DIR`: spec.resolved.json, result.h5 + result.xdmf (the result
// file, io/result_file.hpp), with --csv also reactions.csv and out_of_balance.csv, and result.json
// last (its presence marks a complete directory).
#include <string>

#include "core/error.hpp"
#include "spec/result.hpp"
#include "spec/spec.hpp"

namespace ccmpd::cli {

/// Small filesystem seam (Ninja's DiskInterface idea) so tests can fake it.
class Disk {
 public:
  virtual ~Disk() = default;
  /// Writes `text` to `path` atomically (write_file_atomic: temporary file, fsync, rename, fsync of the directory).
  virtual bool write_file(const std::string& path, const std::string& text, std::string& err) = 0;
  virtual bool make_dirs(const std::string& path, std::string& err) = 0;
};

class RealDisk final : public Disk {
 public:
  bool write_file(const std::string& path, const std::string& text, std::string& err) override;
  bool make_dirs(const std::string& path, std::string& err) override;
};

struct OutputOptions {
  bool csv = false;  // also reactions.csv / out_of_balance.csv (the exports of `ccmpd export --csv`)
};

/// Writes the run's files into dir; all or nothing is promised per file (atomic renames).
Outcome<bool> write_outputs(Disk& disk, const std::string& dir, const Result& result, const Spec& spec, const OutputOptions& options = {});

/// The reactions as CSV: node, coordinates, kind (FEM/PD), F components (io/csv_text.hpp).
std::string reactions_csv(const Result& result, int dim);

/// The per-node out-of-balance map (nodes with a non-zero share of sum F only), when the scene has one.
std::string out_of_balance_csv(const Result& result, int dim);

}  // namespace ccmpd::cli
