// solver.type "petsc" against the direct solver on the coarse crack runs (2D three-point bending,
// 3D Brokenshire tiny), on one rank (the multi-rank runs: tests/cli/petsc_ranks.sh), and its
// refusals: unknown or failing PETSc options (invalid spec at /solver/petsc_options) and a solve
// that does not converge (numerical, /solver).
#include <gtest/gtest.h>

#include "fracture/system_solver.hpp"
#include "test_support.hpp"

namespace ccmpd {
namespace {

using testing::expect_same_load_path;
using testing::load_json;
using testing::parse_or_fail;
using testing::run_or_fail;

nlohmann::json with_solver(nlohmann::json d, const nlohmann::json& solver) {
  d["solver"] = solver;
  return d;
}

std::vector<Error> run_errors(const nlohmann::json& doc) {
  NullProgress progress;
  auto r = run(parse_or_fail(doc), progress);
  EXPECT_FALSE(r) << "the run was expected to fail";
  return r ? std::vector<Error>{} : r.errors();
}

TEST(PetscBackend, ThreePointBendingFollowsTheDirectRun) {
  const auto doc = load_json("jobs/three_point_bending/coarse.json");
  const Result direct = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "direct"}})));
  const Result petsc = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "petsc"}})));
  // The same bond state and typings at every step; the reactions to the solve tolerance.
  const double worst = expect_same_load_path(petsc, direct, {"F_A", "F_B", "F_C", "F_C_scheme2"}, 1e-8);
  EXPECT_LT(worst, 1e-8);
  EXPECT_GT(petsc.extra.at("broken_bonds").get<int>(), 0);
  const auto& num = petsc.extra.at("numerics");
  EXPECT_EQ(num.at("ksp"), "gmres");
  EXPECT_EQ(num.at("pc"), "gamg");
  EXPECT_LE(num.at("worst_residual").get<double>(), 1e-10);
  // Re-solves after break events reuse the preconditioner: far fewer setups than solves.
  const int solves = petsc.extra.at("solver").at("solves").get<int>();
  EXPECT_LT(2 * num.at("pc_setups").get<int>(), solves) << num.dump();
  // ... and recompute from the laws only the rows a change reaches (918 of 15 x 4,141 here).
  const long long recomputed = petsc.extra.at("solver").at("rows_recomputed").get<long long>();
  EXPECT_GT(recomputed, 0);
  EXPECT_LT(recomputed, static_cast<long long>(solves) * static_cast<long long>(petsc.nodes) / 10);
  EXPECT_EQ(petsc.history.back().at("e_r").at("scheme1").get<double>() > 0, true);
  EXPECT_NEAR(petsc.history.back().at("e_r").at("scheme1").get<double>(), direct.history.back().at("e_r").at("scheme1").get<double>(),
              1e-6 * direct.history.back().at("e_r").at("scheme1").get<double>());
}


TEST(PetscBackend, TheCoupledOperatorGetsItsOwnHierarchyWithAGraphThreshold) {
  // The PD seed turns the FEM operator into a coupled one: a new GAMG hierarchy is built for it,
  // with the weak couplings of the PD rows (below 1 % of sqrt(a_ii a_jj)) left out of the
  // aggregation graph. Fewer iterations than the same run with PETSc's threshold 0, which a
  // -pc_gamg_threshold in solver.petsc_options sets and which then stands.
  const auto doc = load_json("tests/specs/brokenshire_tiny.json");
  const Result direct = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "direct"}})));
  const Result coupled = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "petsc"}})));
  const Result plain = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "petsc"}, {"petsc_options", "-pc_gamg_threshold 0"}})));
  expect_same_load_path(coupled, direct, {"F_A", "F_B", "F_C", "F_D"}, 1e-8);
  expect_same_load_path(plain, direct, {"F_A", "F_B", "F_C", "F_D"}, 1e-8);
  const auto& nc = coupled.extra.at("numerics");
  const auto& np = plain.extra.at("numerics");
  EXPECT_EQ(nc.at("gamg_threshold").get<double>(), 0.01) << nc.dump();
  EXPECT_EQ(np.at("gamg_threshold"), "solver.petsc_options") << np.dump();
  // Scheme 1: the cold FEM hierarchy, then the coupled one at the seed (no other rebuild here).
  EXPECT_EQ(nc.at("pc_setups").get<int>(), 2) << nc.dump();
  EXPECT_EQ(nc.at("pc_rebuilds").get<int>(), 1) << nc.dump();
  // The coupled hierarchy, which the break events' re-solves reuse, restricts with a stored P^T;
  // the FEM one, which serves the cold solve alone, with P's transpose product.
  EXPECT_EQ(nc.at("explicit_restrictions").get<int>(), 1) << nc.dump();
  const int its_coupled = coupled.extra.at("solver").at("iterations").get<int>();
  const int its_plain = plain.extra.at("solver").at("iterations").get<int>();
  EXPECT_LT(its_coupled, its_plain * 3 / 4) << its_coupled << " against " << its_plain;
}

TEST(PetscBackend, ABreakWithinThePatternIsWrittenIntoTheKeptMatrix) {
  // A break whose rows stay within the pattern of the PETSc matrix changes only its values (zeros
  // where a broken bond's block vanished); a node switched to PD reaches new columns and builds the
  // matrix anew. Either way the run is the direct run's.
  const auto doc = load_json("jobs/three_point_bending/coarse.json");
  const Result direct = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "direct"}})));
  const Result petsc = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "petsc"}})));
  expect_same_load_path(petsc, direct, {"F_A", "F_B", "F_C", "F_C_scheme2"}, 1e-8);
  const auto& num = petsc.extra.at("numerics");
  const int solves = petsc.extra.at("solver").at("solves").get<int>();
  const auto in_place = num.at("updates_in_place").get<long long>();
  EXPECT_GT(in_place, 0) << num.dump();
  EXPECT_LT(in_place, solves) << num.dump();  // the cold solve and the switches build it
  // A break writes K's rows over in place: only those rows of the system are built again.
  const auto from_changed = num.at("updates_of_changed_rows").get<long long>();
  EXPECT_GT(from_changed, 0) << num.dump();
  EXPECT_LE(from_changed, in_place) << num.dump();
  // A break changes a few hundred rows of the 8,282, not all of them.
  const auto rows = num.at("rows_updated_in_place").get<long long>();
  EXPECT_GT(rows, 0) << num.dump();
  EXPECT_LT(rows, in_place * 2000) << num.dump();
}
TEST(PetscBackend, TheKrylovProductsRunOnABlockCopyOfTheMatrix) {
  // solver.block_operator (default): once a matrix is kept for a second solve (a break written in
  // place), the iterations' products and the finest smoother's run on a copy of it, updated in
  // place with it; GAMG's hierarchy stays built from the AIJ matrix. The copy is BAIJ, or for the
  // 3D state-based rows L + H G (solver.split_dilatation, default; false: BAIJ). The same terms
  // summed in another grouping: the run is the AIJ run's to rounding, iteration for iteration. A
  // 2D (bs 2) and a 3D (bs 3) crack run; the 3D seed zone is wide enough that its breaks switch no node.
  auto tiny = load_json("tests/specs/brokenshire_tiny.json");
  tiny["fracture"]["seed_radius"] = 0.05;
  struct Case {
    nlohmann::json doc;
    nlohmann::json solver;
    std::string op;
  };
  const std::vector<Case> cases = {{load_json("jobs/three_point_bending/coarse.json"), {{"type", "petsc"}}, "baij"},
                                   {tiny, {{"type", "petsc"}}, "split"},
                                   {tiny, {{"type", "petsc"}, {"split_dilatation", false}}, "baij"}};
  for (const auto& k : cases) {
    SCOPED_TRACE(k.doc.at("scene").get<std::string>() + " " + k.solver.dump());
    const Result block = run_or_fail(parse_or_fail(with_solver(k.doc, k.solver)));
    const Result aij = run_or_fail(parse_or_fail(with_solver(k.doc, {{"type", "petsc"}, {"block_operator", false}})));
    const double worst = expect_same_load_path(block, aij, {"F_A", "F_B", "F_C"}, 1e-10);
    EXPECT_LT(worst, 1e-10);
    EXPECT_EQ(block.extra.at("solver").at("iterations"), aij.extra.at("solver").at("iterations"));
    const auto& nb = block.extra.at("numerics");
    const auto& na = aij.extra.at("numerics");
    EXPECT_EQ(nb.at("operator"), k.op) << nb.dump();
    EXPECT_EQ(na.at("operator"), "aij") << na.dump();
    EXPECT_EQ(na.at("block_operator_builds").get<int>(), 0) << na.dump();
    // The kept hierarchy's finest level smooths with the copy too (PCMG hands a level the outer
    // operator only when it is set up): PETSc's smoother holds the outer operator.
    const int copy_solves = nb.at("block_operator_solves").get<int>() + nb.at("split_operator_solves").get<int>();
    EXPECT_GE(copy_solves, 1) << nb.dump();
    EXPECT_EQ(nb.at(k.op == "split" ? "split_operator_solves" : "block_operator_solves").get<int>(), copy_solves) << nb.dump();
    EXPECT_EQ(nb.at("finest_level_on_outer_solves").get<int>(), copy_solves) << nb.dump();
    // A BAIJ copy comes after its hierarchy (at the first kept matrix): the level is pointed at it.
    // The split copy comes with its rows' first solve, where the new hierarchy is built on it.
    if (k.op == "baij") {
      EXPECT_GE(nb.at("finest_level_pointings").get<int>(), 1) << nb.dump();
    }
    EXPECT_EQ(na.at("block_operator_solves").get<int>() + na.at("split_operator_solves").get<int>(), 0) << na.dump();
    // One copy per kept matrix, not one per solve: the matrices built anew and solved once (the
    // cold solve) have none; a split copy follows the breaks in place.
    const int builds = nb.at(k.op == "split" ? "split_operator_builds" : "block_operator_builds").get<int>();
    const int in_place = nb.at("updates_in_place").get<int>();
    EXPECT_GE(builds, 1) << nb.dump();
    EXPECT_LT(builds, in_place + 1) << nb.dump();
    EXPECT_LT(builds, static_cast<int>(block.extra.at("solve_log").size()) - 1) << nb.dump();
    if (k.op == "split") {
      EXPECT_GT(nb.at("split_operator_updates").get<int>(), 0) << nb.dump();
      // L's products read its repeated rows once (the tiny model's interior Hex8 and intact PD
      // rows); the changed rows' diagonals reach the smoother's Jacobi, and A, which only a new
      // hierarchy reads, takes the changed rows when one is built (none here: the same iterations).
      EXPECT_GT(nb.at("split_repeated_rows").get<long long>(), 0) << nb.dump();
      // A break's rewritten rows keep their kind unless their numbers changed (most of them here).
      const auto built = nb.at("split_repeated_rows").get<long long>(), last = nb.at("split_repeated_rows_last").get<long long>();
      EXPECT_LT(last, built) << nb.dump();
      EXPECT_GT(last, built * 9 / 10) << nb.dump();
      EXPECT_GT(nb.at("split_diagonal_updates").get<long long>(), 0) << nb.dump();
      EXPECT_EQ(nb.at("deferred_row_flushes").get<int>(), 0) << nb.dump();
      // The reactions F = K u of the solves on the split operator came from it (against the AIJ
      // run's, from the rows, above).
      EXPECT_GE(nb.at("split_reactions").get<long long>(), copy_solves) << nb.dump();
    }
  }
}

TEST(PetscBackend, BrokenshireTinyFollowsTheDirectRun) {
  const auto doc = load_json("tests/specs/brokenshire_tiny.json");
  const Result direct = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "direct"}})));
  const Result petsc = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "petsc"}})));
  const double worst = expect_same_load_path(petsc, direct, {"F_A", "F_B", "F_C", "F_D"}, 1e-8);
  EXPECT_LT(worst, 1e-8);
  EXPECT_EQ(petsc.extra.at("break_events"), direct.extra.at("break_events"));
  EXPECT_EQ(petsc.extra.at("solver").at("type"), "petsc");
}

TEST(PetscBackend, UnitDirichletRowsGiveTheSameRun) {
  // The Dirichlet rows scaled 1 instead of K_ii: the same answer (GAMG may need more iterations).
  const auto doc = load_json("jobs/three_point_bending/coarse.json");
  const Result diag = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "petsc"}})));
  const Result one = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "petsc"}, {"dirichlet_scale", "one"}})));
  expect_same_load_path(one, diag, {"F_A", "F_B", "F_C"}, 1e-8);
  EXPECT_EQ(one.extra.at("numerics").at("dirichlet_scale"), "one");
}

TEST(PetscBackend, MumpsThroughPetscOptionsRebuildsItsFactorsOnChange) {
  // A distributed LU with fracture.update "refactorize": exact solves, and a factorization of an
  // older K does not solve this one (preonly), so every change of K rebuilds it.
  auto doc = load_json("tests/specs/brokenshire_tiny.json");
  const Result direct = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "direct"}})));
  doc["fracture"]["update"] = "refactorize";
  const Result lu = run_or_fail(parse_or_fail(
      with_solver(doc, {{"type", "petsc"}, {"petsc_options", "-ksp_type preonly -pc_type lu -pc_factor_mat_solver_type mumps"}})));
  expect_same_load_path(lu, direct, {"F_A", "F_B", "F_C", "F_D"}, 1e-8);
  const auto& num = lu.extra.at("numerics");
  EXPECT_EQ(num.at("ksp"), "preonly");
  EXPECT_EQ(num.at("pc"), "lu");
  EXPECT_EQ(num.at("operator"), "aij");  // a factorization makes no products to speed up
  EXPECT_GT(num.at("pc_rebuilds").get<int>(), 0);
  EXPECT_EQ(num.at("pc_setups").get<int>(), num.at("pc_rebuilds").get<int>() + 1);  // scheme 1's KSP: one cold setup
  EXPECT_EQ(num.at("scheme2").at("pc_setups").get<int>(), num.at("scheme2").at("pc_rebuilds").get<int>() + 1);
}

TEST(PetscBackend, MumpsKeepsItsFactorsAndTakesWoodburyRowUpdates) {
  // The default for a factorization: its factors are kept and each changed K is the Woodbury row
  // update of linalg/woodbury.hpp on top of them, as the direct driver does with its UMFPACK LU.
  const auto doc = load_json("jobs/three_point_bending/coarse.json");
  const Result direct = run_or_fail(parse_or_fail(with_solver(doc, {{"type", "direct"}})));
  const Result lu = run_or_fail(parse_or_fail(
      with_solver(doc, {{"type", "petsc"}, {"petsc_options", "-ksp_type preonly -pc_type lu -pc_factor_mat_solver_type mumps"}})));
  expect_same_load_path(lu, direct, {"F_A", "F_B", "F_C", "F_C_scheme2"}, 1e-8);
  const auto& num = lu.extra.at("numerics");
  EXPECT_EQ(num.at("update"), "woodbury");
  EXPECT_EQ(lu.extra.at("scene_parameters").at("fracture").at("update"), "woodbury");
  // Scheme 1's factors of the first solve serve every break event.
  EXPECT_EQ(num.at("pc_setups").get<int>(), 1) << num.dump();
  EXPECT_EQ(num.at("pc_rebuilds").get<int>(), 0) << num.dump();
  EXPECT_EQ(num.at("woodbury_refused").get<int>(), 0) << num.dump();
  EXPECT_EQ(num.at("woodbury_solves").get<int>(), direct.extra.at("break_events").get<int>() + 1) << num.dump();  // the PD seed and each event
  // The changed rows it finds are the direct driver's: the same W columns and largest rank.
  const auto& sd = direct.extra.at("solver");
  const auto& sl = lu.extra.at("solver");
  EXPECT_GT(sd.at("woodbury_columns").get<long long>(), 0);
  EXPECT_EQ(sl.at("woodbury_columns"), sd.at("woodbury_columns"));
  EXPECT_EQ(sl.at("woodbury_max_rank"), sd.at("woodbury_max_rank"));
  EXPECT_LE(num.at("worst_residual").get<double>(), 1e-10);
}

TEST(PetscBackend, WoodburyNeedsAFactorizationAndGmresIsRefused) {
  auto doc = load_json("tests/specs/brokenshire_tiny.json");
  const std::string lu = "-ksp_type preonly -pc_type lu -pc_factor_mat_solver_type mumps";
  doc["fracture"]["update"] = "woodbury";
  EXPECT_TRUE(parse_spec(with_solver(doc, {{"type", "petsc"}, {"petsc_options", lu}})));
  // The last value of an option counts, as in PETSc's database.
  auto gamg_last = parse_spec(with_solver(doc, {{"type", "petsc"}, {"petsc_options", lu + " -ksp_type gmres"}}));
  ASSERT_FALSE(gamg_last);
  EXPECT_EQ(gamg_last.errors()[0].pointer, "/fracture/update");
  EXPECT_NE(gamg_last.errors()[0].reason.find("-ksp_type preonly -pc_type lu"), std::string::npos) << gamg_last.errors()[0].reason;
  doc["fracture"]["update"] = "gmres";
  auto gmres = parse_spec(with_solver(doc, {{"type", "petsc"}, {"petsc_options", lu}}));
  ASSERT_FALSE(gmres);
  EXPECT_EQ(gmres.errors()[0].pointer, "/fracture/update");
}

TEST(PetscBackend, AnOptionPetscDoesNotUseIsAnInvalidSpec) {
  const auto doc = load_json("tests/specs/brokenshire_tiny.json");
  const auto errors = run_errors(with_solver(doc, {{"type", "petsc"}, {"petsc_options", "-ksp_type gmres -ksp_gmres_restrat 30"}}));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].pointer, "/solver/petsc_options");
  EXPECT_EQ(errors[0].kind, ErrorKind::invalid_spec);
  EXPECT_NE(errors[0].reason.find("-ksp_gmres_restrat"), std::string::npos) << errors[0].reason;
  EXPECT_EQ(errors[0].reason.find("-ksp_type,"), std::string::npos) << "a used option was reported: " << errors[0].reason;
}

TEST(PetscBackend, AnUnknownPreconditionerIsAnInvalidSpec) {
  const auto doc = load_json("tests/specs/brokenshire_tiny.json");
  const auto errors = run_errors(with_solver(doc, {{"type", "petsc"}, {"petsc_options", "-pc_type no_such_pc"}}));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].pointer, "/solver/petsc_options");
  EXPECT_EQ(errors[0].kind, ErrorKind::invalid_spec);
  EXPECT_NE(errors[0].reason.find("no_such_pc"), std::string::npos) << errors[0].reason;
}

TEST(PetscBackend, AnIterationLimitBelowConvergenceIsANumericalErrorAtSolver) {
  const auto doc = load_json("tests/specs/brokenshire_tiny.json");
  const auto errors = run_errors(with_solver(doc, {{"type", "petsc"}, {"max_iterations", 2}}));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].pointer, "/solver");
  EXPECT_EQ(errors[0].kind, ErrorKind::numerical);
  EXPECT_NE(errors[0].reason.find("DIVERGED_ITS"), std::string::npos) << errors[0].reason;
  EXPECT_EQ(exit_code(errors[0].kind), 1);
}

TEST(PetscBackend, AFactorizationThatFailsIsNamedNotBlamedOnTheIterationLimit) {
  // MUMPS held to 1 MB of working memory (ICNTL(23)) cannot factorize: a numerical error at
  // /solver that names the failed preconditioner (as the full model's factorization out of memory).
  const auto doc = load_json("tests/specs/brokenshire_tiny.json");
  const auto errors = run_errors(with_solver(
      doc, {{"type", "petsc"}, {"petsc_options", "-ksp_type preonly -pc_type lu -pc_factor_mat_solver_type mumps -mat_mumps_icntl_23 1"}}));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].pointer, "/solver");
  EXPECT_EQ(errors[0].kind, ErrorKind::numerical);
  EXPECT_NE(errors[0].reason.find("the preconditioner failed (FACTOR_"), std::string::npos) << errors[0].reason;
  EXPECT_EQ(errors[0].reason.find("max_iterations"), std::string::npos) << errors[0].reason;
}

TEST(PetscBackend, LuUpdatesAreRefusedAtFractureUpdate) {
  auto doc = with_solver(load_json("tests/specs/brokenshire_tiny.json"), {{"type", "petsc"}});
  doc["fracture"]["update"] = "woodbury";
  auto spec = parse_spec(doc);
  ASSERT_FALSE(spec);
  EXPECT_EQ(spec.errors()[0].pointer, "/fracture/update");
}

}  // namespace
}  // namespace ccmpd

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  const int rc = RUN_ALL_TESTS();
  ccmpd::fracture::finalize_petsc();  // PETSc and MPI end once, after every test
  return rc;
}
