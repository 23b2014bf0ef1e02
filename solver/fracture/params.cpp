#include "fracture/params.hpp"

#include <sstream>

#include "spec/sections.hpp"

namespace ccmpd::fracture {

using nlohmann::json;

const char* update_mode_name(UpdateMode m) {
  return m == UpdateMode::woodbury ? "woodbury" : m == UpdateMode::gmres ? "gmres" : "refactorize";
}

const char* switching_scheme_name(SwitchingScheme s) {
  return s == SwitchingScheme::e_r ? "e_r" : s == SwitchingScheme::d2 ? "d2" : "scheme1";
}

namespace {

UpdateMode update_mode(const std::string& s, UpdateMode fallback) {
  if (s == "woodbury") return UpdateMode::woodbury;
  if (s == "gmres") return UpdateMode::gmres;
  if (s == "refactorize") return UpdateMode::refactorize;
  return fallback;
}

SolverType solver_type(const json& solver) {
  const std::string t = solver.value("type", std::string("direct"));
  if (t == "iterative" || t == "bicgstab") return SolverType::iterative;
  if (t == "petsc") return SolverType::petsc;
  return SolverType::direct;
}

}  // namespace

bool petsc_options_factorize(const std::string& options) {
  // The last value of an option counts (as in PETSc's database).
  std::istringstream in(options);
  std::string tok, ksp, pc, key;
  while (in >> tok) {
    if (key == "-ksp_type") ksp = tok;
    if (key == "-pc_type") pc = tok;
    key = tok;
  }
  return ksp == "preonly" && pc == "lu";
}

void read_params(const json& d, const Defaults& defaults, double s0_of_G0, Params& p) {
  const json& load = object_or_empty(d, "loading");
  p.final_displacement = load.value("final_displacement", defaults.final_displacement);
  p.steps = static_cast<int>(load.value("steps", static_cast<double>(defaults.steps)));
  p.G0 = d.contains("material") ? d["material"].value("G0", 0.0) : 0.0;
  const json& fr = object_or_empty(d, "fracture");
  p.s0 = fr.contains("s0") ? fr["s0"].get<double>() : s0_of_G0;
  p.break_tolerance = fr.value("break_tolerance", 1e-9);
  p.max_events = static_cast<int>(fr.value("max_events", 100000.0));
  p.seed_radius = fr.value("seed_radius", defaults.seed_radius);
  p.seed_fraction = fr.value("seed_fraction", 0.5);
  p.scheme2 = fr.value("scheme2", true);
  SolverParams& s = p.solver;
  s.update = update_mode(fr.value("update", std::string()), defaults.update);
  s.update_rank = static_cast<int>(fr.value("update_rank", 600.0));
  s.update_new_rows = static_cast<int>(fr.value("update_new_rows", 0.0));
  s.update_iterations = static_cast<int>(fr.value("update_iterations", static_cast<double>(defaults.update_iterations)));
  s.lu_residual_tol = defaults.lu_residual_tol;
  s.metis = defaults.metis;
  const json& so = object_or_empty(d, "solver");
  s.type = solver_type(so);
  // PETSc re-solves a changed K with its reused preconditioner: there is no LU to update.
  if (s.type == SolverType::petsc && !fr.contains("update")) s.update = UpdateMode::refactorize;
  s.petsc_options = so.value("petsc_options", std::string());
  // A PETSc factorization (preonly + LU, e.g. MUMPS) keeps its factors and takes Woodbury row updates.
  if (s.type == SolverType::petsc && !fr.contains("update") && petsc_options_factorize(s.petsc_options)) s.update = UpdateMode::woodbury;
  s.dirichlet_scale = so.value("dirichlet_scale", std::string("diagonal")) == "one" ? DirichletScale::one : DirichletScale::diagonal;
  s.rebuild_factor = so.value("rebuild_factor", 3.0);
  s.block_operator = so.value("block_operator", true);
  s.split_dilatation = so.value("split_dilatation", true);
  s.preconditioner = so.value("preconditioner", std::string("jacobi")) == "ilut" ? Preconditioner::ilut : Preconditioner::jacobi;
  s.tolerance = so.value("tolerance", 1e-10);
  s.max_iterations = static_cast<int>(so.value("max_iterations", 5000.0));
  const json& sw = object_or_empty(d, "switching");
  SwitchingParams& w = p.switching;
  const std::string scheme = sw.value("scheme", std::string("scheme1"));
  w.scheme = scheme == "e_r" ? SwitchingScheme::e_r : scheme == "d2" ? SwitchingScheme::d2 : SwitchingScheme::scheme1;
  w.e_r_target = sw.value("e_r_target", 0.0);
  w.max_pd_nodes = static_cast<long long>(sw.value("max_pd_nodes", 0.0));
  w.d2_threshold = sw.value("d2_threshold", 0.0);
  w.centres = static_cast<int>(sw.value("centres", 1.0));
  w.post_scheme1 = sw.value("post_scheme1", true);
  p.snapshot_steps = snapshot_steps(d, p.steps, defaults.snapshot_count);
}

std::vector<Error> check_params(const json& d, const Params& p, const char* scene) {
  std::vector<Error> errors;
  const json& fr = object_or_empty(d, "fracture");
  const bool has_G0 = d.contains("material") && d["material"].contains("G0");
  if (!has_G0 && !fr.contains("s0"))
    errors.push_back({"/material/G0", std::string(scene) + " needs the fracture energy G0 (or fracture.s0)"});
  // Row updates and GMRES work on an LU factorization, which the iterative backend does not have;
  // PETSc has one for Woodbury updates when its options make the KSP a factorization.
  const bool petsc_lu = p.solver.type == SolverType::petsc && petsc_options_factorize(p.solver.petsc_options);
  if (p.solver.type != SolverType::direct && fr.contains("update") && fr["update"] != "refactorize" &&
      !(petsc_lu && fr["update"] == "woodbury")) {
    const std::string instead = p.solver.type == SolverType::petsc
                                    ? "; with solver.type \"petsc\", \"woodbury\" needs solver.petsc_options that make PETSc a "
                                      "factorization (-ksp_type preonly -pc_type lu), else the backend reuses its preconditioner"
                                    : " (the iterative solver warm-starts every solve instead)";
    errors.push_back({"/fracture/update", "\"" + fr["update"].get<std::string>() + "\" updates an LU factorization: it needs solver.type \"direct\"" +
                                              instead + "; use \"refactorize\" or leave fracture.update out"});
  }
  const json& so = object_or_empty(d, "solver");
  if (p.solver.type != SolverType::petsc)
    for (const char* key : {"petsc_options", "dirichlet_scale", "rebuild_factor", "block_operator", "split_dilatation"})
      if (so.contains(key)) errors.push_back({std::string("/solver/") + key, "applies to solver.type \"petsc\" only"});
  if (p.steps < 1) errors.push_back({"/loading/steps", "must be at least 1"});
  if ((has_G0 || fr.contains("s0")) && !(p.s0 > 0.0)) errors.push_back({"/fracture/s0", "the critical stretch must be positive"});
  // The schema bounds the values; these are the keys a scheme cannot run without (and a defence
  // for documents that bypass the schema).
  const json& sw = object_or_empty(d, "switching");
  const SwitchingParams& w = p.switching;
  if (w.scheme == SwitchingScheme::e_r && !(w.e_r_target > 0.0))
    errors.push_back({"/switching/e_r_target", sw.contains("e_r_target")
                                                   ? "must be positive (the e_r of (89)/(91) the growth aims at)"
                                                   : "switching.scheme \"e_r\" needs the target e_r (a positive number)"});
  if (w.scheme == SwitchingScheme::d2 && !(w.d2_threshold > 0.0))
    errors.push_back({"/switching/d2_threshold", sw.contains("d2_threshold") ? "must be positive (a D^2(u) of (90), 1/m)"
                                                                            : "switching.scheme \"d2\" needs the D^2(u) threshold (a positive number)"});
  if (w.max_pd_nodes < 0) errors.push_back({"/switching/max_pd_nodes", "must be at least 0 (0: no budget)"});
  if (w.centres < 1) errors.push_back({"/switching/centres", "must be at least 1"});
  return errors;
}

json describe(const Params& p) {
  const SolverParams& s = p.solver;
  return {{"s0", p.s0},
          {"break_tolerance", p.break_tolerance},
          {"max_events", p.max_events},
          {"seed_radius", p.seed_radius},
          {"seed_fraction", p.seed_fraction},
          {"scheme2", p.scheme2},
          {"update", update_mode_name(s.update)},
          {"update_rank", s.update_rank},
          {"update_new_rows", s.update_new_rows},
          {"update_iterations", s.update_iterations}};
}

json describe_switching(const SwitchingParams& s) {
  json j = {{"scheme", switching_scheme_name(s.scheme)}};
  if (s.scheme == SwitchingScheme::e_r) {
    j["e_r_target"] = s.e_r_target;
    j["centres"] = s.centres;
  }
  if (s.scheme == SwitchingScheme::d2) j["d2_threshold"] = s.d2_threshold;
  if (s.adaptive()) {
    j["max_pd_nodes"] = s.max_pd_nodes;
    j["post_scheme1"] = s.post_scheme1;
  }
  return j;
}

}  // namespace ccmpd::fracture
