// ccmpd command line: run / validate a spec, export a result file (and the service commands registered by server/).
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>

#include "scenes/brokenshire.hpp"
#include "commands/commands.hpp"
#include "commands/nightly_commands.hpp"
#include "fracture/system_solver.hpp"
#include "io/result_file.hpp"
#include "output.hpp"
#include "scenes/run.hpp"
#include "spec/spec.hpp"

namespace {

using namespace ccmpd;

// A failure exits with exit_code(kind) of its first error (core/error.hpp): 2 invalid spec,
// 3 refused for resources, 1 any other failure.
constexpr int exit_ok = 0;
constexpr int exit_failed = 1;

/// Progress lines on stderr, at most a few a second.
class StderrProgress final : public Progress {
 public:
  explicit StderrProgress(bool quiet) : quiet_(quiet) {}
  void report(double fraction, std::string_view stage) override {
    if (quiet_) return;
    const auto now = std::chrono::steady_clock::now();
    if (stage == last_stage_ && now - last_ < std::chrono::milliseconds(250) && fraction < 1.0) return;
    last_ = now;
    last_stage_ = std::string(stage);
    std::fprintf(stderr, "[%3.0f%%] %.*s\n", 100.0 * fraction, static_cast<int>(stage.size()), stage.data());
  }

 private:
  bool quiet_;
  std::string last_stage_;
  std::chrono::steady_clock::time_point last_{};
};

int report_errors(const std::vector<Error>& errors, const std::string& what) {
  for (const auto& e : errors) {
    std::fprintf(stderr, "ccmpd: %s: %s: %s\n", what.c_str(), e.pointer.empty() ? "(spec)" : e.pointer.c_str(), e.reason.c_str());
  }
  return errors.empty() ? exit_failed : exit_code(errors.front().kind);
}

Outcome<Spec> load_spec(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Error{"", "cannot read spec file '" + path + "'"};
  std::stringstream buf;
  buf << in.rdbuf();
  return parse_spec_text(buf.str());
}

int cmd_validate(const std::string& path) {
  auto spec = load_spec(path);
  if (!spec) return report_errors(spec.errors(), "invalid spec " + path);
  // The discretisation the run will use: brokenshire refines grid.dx by grid.resolution first.
  double horizon = spec->horizon, m = spec->m, dx = spec->dx;
  if (spec->scene == "brokenshire") {
    const auto d = brokenshire::resolved_discretisation(*spec);
    horizon = d.horizon;
    m = d.m;
    dx = d.dx;
  }
  std::fprintf(stderr, "ccmpd: %s is a valid %s spec (horizon %.6g, m %.6g, dx %.6g, sha256 %s)\n", path.c_str(), spec->scene.c_str(),
               horizon, m, dx, spec_hash(*spec).c_str());
  return exit_ok;
}

/// The rank and size mpirun gave this process (OpenMPI, or any PMI launcher), before MPI starts.
int launcher_value(const char* const* names, int fallback) {
  for (const char* const* n = names; *n != nullptr; ++n)
    if (const char* v = std::getenv(*n); v != nullptr && *v != '\0') return std::atoi(v);
  return fallback;
}
int launched_ranks() {
  static const char* const names[] = {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE", nullptr};
  return launcher_value(names, 1);
}
int launched_rank() {
  static const char* const names[] = {"OMPI_COMM_WORLD_RANK", "PMI_RANK", "PMIX_RANK", nullptr};
  return launcher_value(names, 0);
}

/// Ends PETSc and MPI when a distributed run leaves cmd_run, whichever way.
struct PetscFinalizer {
  bool active = false;
  ~PetscFinalizer() {
    if (active) fracture::finalize_petsc();
  }
};

int cmd_run(const std::string& path, const std::string& out_dir, bool csv, bool quiet) {
  const int ranks = launched_ranks();
  const bool rank0 = launched_rank() == 0;
  auto spec = load_spec(path);
  if (!spec) return rank0 ? report_errors(spec.errors(), "invalid spec " + path) : exit_code(spec.errors().front().kind);
  const bool petsc = spec->doc.contains("solver") && spec->doc["solver"].value("type", std::string()) == "petsc";
  if (ranks > 1 && !petsc) {
    // Every rank would run the whole serial job and write the same files.
    if (rank0)
      std::fprintf(stderr, "ccmpd: invalid spec %s: /solver/type: %d MPI ranks need solver.type \"petsc\" (the other backends run on one process)\n",
                   path.c_str(), ranks);
    return exit_code(ErrorKind::invalid_spec);
  }
  PetscFinalizer finalizer;
  int rank = 0;
  if (petsc) {
    rank = fracture::init_petsc().rank;
    finalizer.active = true;
  }
  // The driver is replicated on every rank: rank 0 speaks and writes, the others only compute.
  StderrProgress progress(quiet || rank != 0);
  auto result = run(*spec, progress);
  if (rank != 0) return result ? exit_ok : exit_code(result.errors().front().kind);
  if (!result) return report_errors(result.errors(), "run failed");
  for (const auto& w : result->warnings) std::fprintf(stderr, "ccmpd: warning: %s\n", w.c_str());
  if (!out_dir.empty()) {
    cli::RealDisk disk;
    auto written = cli::write_outputs(disk, out_dir, *result, *spec, cli::OutputOptions{csv});
    if (!written) return report_errors(written.errors(), "cannot write results");
  }
  std::cout << to_json(*result, *spec).dump(2) << std::endl;
  return exit_ok;
}

/// `ccmpd export FILE --csv DIR`: the CSV exports of a stored result file (io::export_csv). Bad
/// input (no file, not HDF5, not a result file, no node arrays) exits 2; a failed write 1.
int cmd_export(const std::string& h5, const std::string& csv_dir) {
  auto index = io::read_field_index(h5);
  if (index && index->format.rfind("ccmpd-result/", 0) != 0)
    index = Error{"", h5 + " is not a ccmpd result file (no format attribute 'ccmpd-result/N')", ErrorKind::invalid_spec};
  if (!index) {
    for (const auto& e : index.errors()) std::fprintf(stderr, "ccmpd: export: %s\n", e.reason.c_str());
    return exit_code(ErrorKind::invalid_spec);
  }
  auto written = io::export_csv(h5, csv_dir);
  if (!written) return report_errors(written.errors(), "export");
  for (const auto& f : *written) std::fprintf(stderr, "ccmpd: wrote %s\n", f.c_str());
  return exit_ok;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "ccmpd: coupled classical-continuum / peridynamic (CCM-PD) mechanics and its overall-equilibrium check\n"
      "(Ongaro et al., CMAME 2021). Exit codes: 0 ok, 1 run failed, 2 invalid spec, 3 refused (resources)."};
  app.set_version_flag("--version", std::string(ccmpd::code_version()));
  app.require_subcommand(1);

  std::string spec_path, out_dir;
  bool quiet = false;
  auto* run_cmd = app.add_subcommand("run", "Run one spec; prints the result JSON on stdout, progress on stderr (mpirun -n N ccmpd run SPEC distributes a solver.type \"petsc\" run over N ranks; rank 0 prints and writes)");
  run_cmd->add_option("spec", spec_path, "spec file (JSON)")->required();
  bool run_csv = false;
  run_cmd->add_option("--out", out_dir, "also write result.json, spec.resolved.json, result.h5 and result.xdmf into DIR (docs/result_file.md)");
  run_cmd->add_flag("--csv", run_csv, "with --out: also write reactions.csv and out_of_balance.csv (as `ccmpd export --csv`)");
  run_cmd->add_flag("-q,--quiet", quiet, "no progress lines");

  std::string validate_path;
  auto* validate_cmd = app.add_subcommand("validate", "Check a spec (schema and semantic rules) without running it");
  validate_cmd->add_option("spec", validate_path, "spec file (JSON)")->required();

  std::string export_file, export_csv_dir;
  auto* export_cmd = app.add_subcommand("export", "Export the node arrays of a result file (DIR/result.h5 of `ccmpd run --out DIR`) as CSV");
  export_cmd->add_option("file", export_file, "result file (result.h5)")->required();
  export_cmd->add_option("--csv", export_csv_dir, "write reactions.csv (and out_of_balance.csv where the file has the map) into DIR")->required();

  auto service_commands = ccmpd::server::register_service_commands(app);  // serve, study (server/)
  auto nightly_commands = ccmpd::server::register_nightly_commands(app);  // baseline, compare, nightly, slurm-task

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  if (service_commands->selected()) return service_commands->run();
  if (nightly_commands->selected()) return nightly_commands->run();
  if (*run_cmd) {
    if (run_csv && out_dir.empty()) {
      std::fprintf(stderr, "ccmpd: run: --csv needs --out DIR\n");
      return exit_code(ErrorKind::invalid_spec);
    }
    return cmd_run(spec_path, out_dir, run_csv, quiet);
  }
  if (*export_cmd) return cmd_export(export_file, export_csv_dir);
  if (*validate_cmd) return cmd_validate(validate_path);
  return exit_failed;
}
