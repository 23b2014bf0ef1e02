#pragma once
// Files written by `ccmpd run --out DIR`: result.json, spec.resolved.json, reactions.csv.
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

/// Writes the run's files into dir; all or nothing is promised per file (atomic renames).
Outcome<bool> write_outputs(Disk& disk, const std::string& dir, const Result& result, const Spec& spec);

/// The reactions as CSV: node, coordinates, kind (FEM/PD), F components.
std::string reactions_csv(const Result& result, int dim);

/// The per-node out-of-balance map (nodes with a non-zero share of sum F only), when the scene has one.
std::string out_of_balance_csv(const Result& result, int dim);

}  // namespace ccmpd::cli
