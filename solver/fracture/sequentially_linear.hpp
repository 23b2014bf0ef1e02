#pragma once
// The sequentially linear crack driver of section 5 (Ni et al. 2019), written once for the 2D and
// 3D crack scenes. Per load step lambda (the loaded dof at lambda times its unit value):
//   1. solve the unit load for the current bond state and typing (UnitOperator);
//   2. before the seed: when the FEM field stretches a bond of the seed zone to seed_fraction * s0,
//      the seed zone becomes PD and the step is solved again;
//   3. after the seed: while lambda * s_max > s0 over the alive bonds of PD nodes, break every bond
//      with s >= (1 - break_tolerance) s_max, switch FEM nodes to PD around broken bonds
//      (scheme 1: radius delta) and solve again at the same load (max_events bounds the re-solves);
//   4. with an adaptive switching.scheme, once nothing breaks at this load: grow the run's typing
//      by its law (adaptive_switching.hpp: "e_r" where the spurious reactions are largest while e_r
//      is above the target, "d2" into the nodes next to it whose D^2(u) exceeds the threshold), up
//      to switching.max_pd_nodes,
//      and go back to 3 at the same load (the row updates make the re-solve cheap);
//   5. post-process the same bond state with the scheme 2 typing (radius 2 delta from the seed
//      and the broken bonds) and, for an adaptive run, the scheme 1 typing (radius delta);
//   6. record the reactions and e_r (89)/(91) of every typing, and the snapshot fields.
//
// What varies is the bond model (lps::Model, lps3d::Model: the laws and the operator) and the scene,
// which provides: the constraints `bc` (the loaded dof at its unit value), the ascending `seed_zone`,
// `switch_nodes(kind, has_broken, radius, blocked)`, `on_break(p, q)` (crack tip or front),
// `support_reactions(F)` (the reactions that enter e_r) and their component `reaction_component`,
// `allowed` (nodes that may be PD) and `layer(p, visit)` (the nodes one grid step from p, for the
// "e_r" growth), `record(h, lambda, s1, s2)` (the scene's history keys), `damage(model)` and
// `tip_text()` (for progress lines).
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "core/elapsed.hpp"
#include "fracture/adaptive_switching.hpp"
#include "fracture/params.hpp"
#include "fracture/unit_operator.hpp"
#include "models/pddo.hpp"
#include "core/progress.hpp"
#include "spec/result.hpp"
#include "core/stability.hpp"

namespace ccmpd::fracture {

/// The switching rule, as a flood fill: every FEM node that `reach(p, visit)` visits from a PD
/// node p with a bond broken during the run becomes PD where `allowed`, repeated from each new PD
/// node that has broken bonds of its own until no node changes; `blocked` counts the nodes refused.
template <class Reach>
std::vector<NodeKind> grow_pd_region(const std::vector<NodeKind>& kind, const std::vector<std::uint8_t>& has_broken,
                                     const std::vector<std::uint8_t>& allowed, Reach&& reach, std::size_t& blocked) {
  const std::size_t n = kind.size();
  std::vector<NodeKind> out = kind;
  std::vector<std::size_t> todo;
  std::vector<std::uint8_t> done(n, 0), refused(n, 0);
  for (std::size_t p = 0; p < n; ++p)
    if (out[p] == NodeKind::pd && has_broken[p] != 0) todo.push_back(p);
  blocked = 0;
  while (!todo.empty()) {
    const std::size_t p = todo.back();
    todo.pop_back();
    if (done[p] != 0) continue;
    done[p] = 1;
    reach(p, [&](std::size_t q) {
      if (out[q] == NodeKind::pd) return;
      if (allowed[q] == 0) {
        if (refused[q] == 0) ++blocked;
        refused[q] = 1;
        return;
      }
      out[q] = NodeKind::pd;
      if (has_broken[q] != 0) todo.push_back(q);  // a new PD node with broken bonds switches its own
    });
  }
  return out;
}

/// The bonds of the nodes in `include` (ascending) with the largest positive unit-load stretch
/// s1, and every bond within (1 - tolerance) s1 of it.
struct Critical {
  double s1 = 0.0;
  std::vector<std::pair<std::size_t, std::size_t>> bonds;
};
template <class Model>
Critical most_stretched(const Model& m, const std::vector<double>& u1, const std::vector<std::size_t>& include, double tolerance) {
  Critical c;
  const std::size_t S = m.S();
  for (std::size_t p : include)
    for (std::size_t s = 0; s < S; ++s)
      if (m.bond_alive(p, s)) c.s1 = std::max(c.s1, bond_stretch(m, u1, p, s));
  if (c.s1 <= 0.0) return c;
  for (std::size_t p : include)
    for (std::size_t s = 0; s < S; ++s)
      if (m.bond_alive(p, s) && bond_stretch(m, u1, p, s) >= (1.0 - tolerance) * c.s1) c.bonds.push_back({p, s});
  return c;
}

inline std::vector<std::size_t> pd_nodes_of(const std::vector<NodeKind>& kind) {
  std::vector<std::size_t> out;
  for (std::size_t p = 0; p < kind.size(); ++p)
    if (kind[p] == NodeKind::pd) out.push_back(p);
  return out;
}

/// A number for progress lines and warnings (3 significant digits).
inline std::string short_number(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", v);
  return b;
}

/// The post-processing typing of section 5.1 for a bond state: the seed (once seeded) and every
/// node with a broken bond (where `allowed`) are PD, then the scene's switching rule with `radius`
/// (scheme 1: delta, scheme 2: 2 delta). For a scheme 1 run it is the run's own typing, whose
/// growth is the same closure taken event by event.
template <class Scene>
std::vector<NodeKind> scheme_typing(const Scene& scene, std::size_t n, bool seeded, const std::vector<std::uint8_t>& has_broken, double radius) {
  std::vector<NodeKind> k(n, NodeKind::fem);
  if (seeded)
    for (std::size_t p : scene.seed_zone) k[p] = NodeKind::pd;
  for (std::size_t p = 0; p < n; ++p)
    if (has_broken[p] != 0 && scene.allowed[p] != 0) k[p] = NodeKind::pd;
  std::size_t blocked = 0;
  return scene.switch_nodes(k, has_broken, radius, blocked);
}

/// Runs the driver on `model` (changed in place: the final bond state and typing) and fills the
/// scene-independent parts of `r`: history, snapshots, reactions, node kinds, counts, solver
/// statistics and timings. The scene adds its geometry (coordinates, cells) and parameters.
template <class Model, class Block, class Scene>
std::optional<std::vector<Error>> run_sequentially_linear(Model& model, Scene& scene, const Params& P, Progress& progress, Result& r) {
  using Operator = UnitOperator<Model, Block>;
  constexpr std::size_t dim = Model::dim;
  const std::size_t n = model.nodes();
  const auto t_loop = Clock::now();
  SolveCounters cnt;
  const SwitchingParams& W = P.switching;
  const bool adaptive = W.adaptive(), post1 = adaptive && W.post_scheme1;
  const char* run_key = W.scheme == SwitchingScheme::e_r ? "adaptive" : W.scheme == SwitchingScheme::d2 ? "d2" : "scheme1";
  // s1: the run's own typing; s2: the scheme 2 post-processing; s3: scheme 1 post-processing of an adaptive run.
  Operator s1(P.solver, progress), s2(P.solver, progress);
  std::unique_ptr<Operator> s3 = post1 ? std::make_unique<Operator>(P.solver, progress) : nullptr;
  std::vector<std::uint8_t> has_broken(n, 0);  // node has a bond broken during the run
  std::vector<std::uint8_t> constrained(n, 0);  // node with a support or the load
  for (const auto& c : scene.bc) constrained[c.dof / dim] = 1;
  std::vector<NodeKind> kind1 = model.kind, kind2 = model.kind;
  std::vector<double> d2_unit;  // "d2": D^2(u1) of the last solve (empty: not computed since)
  long long adaptive_solves = 0;
  int budget_steps = 0, budget_first = -1, stuck_steps = 0, stuck_first = -1, met_steps = 0, coupled_steps = 0;
  double adaptive_s = 0;
  bool seeded = false, changed = true, changed_since_post = true, stopped = false;
  int events = 0, growth_start = -1, seed_step = -1;
  long long broken_pairs = 0;
  std::size_t blocked_total = 0;
  double check_s = 0, post_s = 0;
  Critical crit, seed_crit;
  // [step, break events so far, wall s, iterations, of which the linear solve's s] per scheme 1 solve
  nlohmann::json solve_log = nlohmann::json::array();
  std::size_t next_snapshot = 0;
  const bool iterative = P.solver.type != SolverType::direct;  // BiCGSTAB or PETSc: iterations per solve
  const bool petsc = P.solver.type == SolverType::petsc;
  const std::string solver_word = petsc ? "PETSc" : iterative ? "BiCGSTAB" : "UMFPACK";
  auto step_text = [&](int step) { return "step " + std::to_string(step) + "/" + std::to_string(P.steps); };
  // D^2 (90) of every node, each rank computing the nodes it owns on the distributed backend.
  auto d2_field = [&](const Model& m, const std::vector<double>& u) {
    return s1.node_field(n, [&](std::size_t first, std::size_t last) { return pddo::d2_indicator(m, u, first, last); });
  };

  for (int step = 1; step <= P.steps && !stopped; ++step) {
    if (progress.cancel_requested()) return std::vector<Error>{{"", "cancelled", ErrorKind::cancelled}};
    const double lam = P.final_displacement * step / P.steps;
    const double fraction = static_cast<double>(step - 1) / P.steps;
    int breaks_step = 0, solves_step = 0, adaptive_step = 0;
    bool budget_hit = false, stuck = false;
    while (true) {
      if (changed) {
        // A solve of a large model takes minutes: say which one runs.
        progress.report(fraction, step_text(step) + ": solving (" + solver_word + ", " + std::to_string(dim * n) + " dofs, " +
                                      std::to_string(pd_nodes_of(model.kind).size()) + " PD nodes)");
        const auto t1 = Clock::now();
        const double solve_s0 = cnt.solve_s;
        if (auto e = s1.solve(model, scene.bc, fraction, cnt)) return e;
        // Each solve's cost (not in the history, which nightly comparisons compare key by key).
        solve_log.push_back({step, events, seconds_since(t1), s1.last.iterations, cnt.solve_s - solve_s0});
        ++solves_step;
        d2_unit.clear();
        const auto tc = Clock::now();
        crit = seeded ? most_stretched(model, s1.u, pd_nodes_of(model.kind), P.break_tolerance) : Critical{};
        if (!seeded) seed_crit = most_stretched(model, s1.u, scene.seed_zone, 0.0);
        check_s += seconds_since(tc);
        changed = false;
      }
      if (!seeded && lam * seed_crit.s1 >= P.seed_fraction * P.s0) {
        for (std::size_t p : scene.seed_zone) model.kind[p] = NodeKind::pd;
        seeded = true;
        seed_step = step;
        changed = changed_since_post = true;
        continue;
      }
      if (seeded && lam * crit.s1 > P.s0) {
        if (events >= P.max_events) {
          r.warnings.push_back("fracture.max_events (" + std::to_string(P.max_events) + ") reached at step " + std::to_string(step) +
                               ": the run stops here");
          stopped = true;
          break;
        }
        ++events;
        for (auto [p, s] : crit.bonds) {
          if (!model.bond_alive(p, s) || lam * bond_stretch(model, s1.u, p, s) <= P.s0) continue;
          const auto q = static_cast<std::size_t>(model.neighbour(p, s));
          model.cut(p, s);
          has_broken[p] = has_broken[q] = 1;
          ++broken_pairs;
          ++breaks_step;
          scene.on_break(p, q);
        }
        std::size_t blocked = 0;
        model.kind = scene.switch_nodes(model.kind, has_broken, model.delta, blocked);
        blocked_total = std::max(blocked_total, blocked);
        if (growth_start < 0) growth_start = step;
        // Progress inside a step: an unstable crack run breaks hundreds of bonds at one load.
        progress.report(fraction, step_text(step) + ", break event " + std::to_string(events) + ": broken " + std::to_string(broken_pairs) +
                                      scene.tip_text());
        changed = changed_since_post = true;
        continue;
      }
      // Nothing breaks at this load: the adaptive scheme's law grows the run's typing (coupled runs only).
      if (adaptive && seeded) {
        const auto ta = Clock::now();
        Growth g;
        std::string why;
        if (W.scheme == SwitchingScheme::e_r) {
          const double er_now = out_of_balance(scene.support_reactions(s1.F, lam));
          if (er_now > W.e_r_target) {
            why = "e_r " + short_number(er_now) + " above the target " + short_number(W.e_r_target);
            const auto r_spur = spurious_reactions(s1.column_sums(Scene::reaction_component), s1.u, dim);
            g = grow_at_largest_spurious(model.kind, r_spur, constrained, scene.allowed, W.centres, W.max_pd_nodes,
                                         [&](std::size_t p, auto&& visit) { scene.layer(p, visit); });
            budget_hit = g.budget && g.added == 0;
            stuck = !g.budget && g.added == 0;
          }
        } else {
          if (d2_unit.empty()) d2_unit = d2_field(model, s1.u);  // D^2(u1) (90); D^2(lambda u1) = lambda D^2(u1)
          why = "D2(u) above " + short_number(W.d2_threshold);
          g = grow_above_d2(model.kind, d2_unit, lam, W.d2_threshold, scene.allowed, W.max_pd_nodes,
                            [&](std::size_t p, auto&& visit) { scene.layer(p, visit); });
          budget_hit = g.budget && g.added == 0;
        }
        adaptive_s += seconds_since(ta);
        if (g.added > 0) {
          model.kind = std::move(g.kind);
          ++adaptive_step;
          progress.report(fraction, step_text(step) + ": " + why + ": " + std::to_string(g.added) + " nodes to PD (" +
                                        std::to_string(pd_nodes_of(model.kind).size()) + " PD nodes)");
          changed = true;
          continue;
        }
      }
      break;
    }
    if (stopped && changed) break;
    // The post-processing typings of the same bond state, solved at the same load: scheme 2
    // (2 delta, and every PD node of the scheme 1 typing) and, for an adaptive run, scheme 1.
    const auto tp = Clock::now();
    if ((P.scheme2 || post1) && changed_since_post) {
      kind1 = post1 ? scheme_typing(scene, n, seeded, has_broken, model.delta) : model.kind;
      if (post1) {
        if (kind1 == model.kind) {
          s3->adopt(s1);  // the same typing, bond state and supports: the same K and u (no solve)
        } else {
          Model m1 = model;
          m1.kind = kind1;
          s3->warm_start_from(s1);
          progress.report(fraction, step_text(step) + ": solving the scheme 1 typing (" + solver_word + ")");
          if (auto e = s3->solve(m1, scene.bc, fraction, cnt)) return e;
        }
      }
      if (P.scheme2) {
        kind2 = scheme_typing(scene, n, seeded, has_broken, 2.0 * model.delta);
        for (std::size_t p = 0; p < n; ++p)
          if (kind1[p] == NodeKind::pd) kind2[p] = NodeKind::pd;
        if (kind2 == model.kind) {
          s2.adopt(s1);
        } else {
          Model m2 = model;
          m2.kind = kind2;
          s2.warm_start_from(s1);
          progress.report(fraction, step_text(step) + ": solving the scheme 2 typing (" + solver_word + ")");
          if (auto e = s2.solve(m2, scene.bc, fraction, cnt)) return e;
        }
      }
      changed_since_post = false;
    }
    post_s += seconds_since(tp);
    const double er_run = out_of_balance(scene.support_reactions(s1.F, lam));
    nlohmann::json er = {{run_key, er_run}};
    if (post1) er["scheme1"] = out_of_balance(scene.support_reactions(s3->F, lam));
    nlohmann::json h = {{"step", step},
                        {"load", lam},
                        {"broken_bonds", broken_pairs},
                        {"breaks", breaks_step},
                        {"solves", solves_step},
                        {"residual", s1.last.residual}};
    if (iterative) h["iterations"] = s1.last.iterations;
    const std::size_t npd = pd_nodes_of(model.kind).size();
    h["pd_nodes"] = npd;
    if (P.scheme2) {
      er["scheme2"] = out_of_balance(scene.support_reactions(s2.F, lam));
      h["pd_nodes_scheme2"] = pd_nodes_of(kind2).size();
    }
    h["e_r"] = er;
    if (adaptive) {
      h["adaptive_solves"] = adaptive_step;
      if (post1) h["pd_nodes_scheme1"] = pd_nodes_of(kind1).size();
      adaptive_solves += adaptive_step;
      if (seeded) ++coupled_steps;
      if (budget_hit) {
        ++budget_steps;
        if (budget_first < 0) budget_first = step;
      }
      if (stuck) {
        ++stuck_steps;
        if (stuck_first < 0) stuck_first = step;
      }
    }
    if (W.scheme == SwitchingScheme::e_r) {
      const bool met = er_run <= W.e_r_target;
      h["target_met"] = met;
      if (met && seeded) ++met_steps;
    }
    scene.record(h, lam, s1.F, P.scheme2 ? &s2.F : nullptr);
    r.history.push_back(std::move(h));
    // A run that max_events stops keeps its last state as a snapshot too.
    if ((next_snapshot < P.snapshot_steps.size() && P.snapshot_steps[next_snapshot] <= step) || stopped) {
      while (next_snapshot < P.snapshot_steps.size() && P.snapshot_steps[next_snapshot] <= step) ++next_snapshot;
      const auto ts = Clock::now();
      FieldSnapshot snap;
      snap.step = step;
      snap.load = lam;
      snap.displacement.resize(dim * n);
      for (std::size_t k = 0; k < dim * n; ++k) snap.displacement[k] = lam * s1.u[k];
      snap.damage = scene.damage(model);
      snap.d2 = d2_field(model, snap.displacement);  // D^2(u), (90), over the alive bonds
      snap.node_kind.resize(n);
      for (std::size_t p = 0; p < n; ++p) snap.node_kind[p] = static_cast<int>(model.kind[p]);
      if (P.scheme2) {  // the scheme 2 typing of this bond state (kind2: recomputed whenever bonds broke)
        snap.node_kind_scheme2.resize(n);
        for (std::size_t p = 0; p < n; ++p) snap.node_kind_scheme2[p] = static_cast<int>(kind2[p]);
      }
      r.snapshots.push_back(std::move(snap));
      post_s += seconds_since(ts);
    }
    progress.report(static_cast<double>(step) / P.steps,
                    step_text(step) + ": broken " + std::to_string(broken_pairs) + ", PD nodes " + std::to_string(npd) + scene.tip_text());
  }
  const double loop_s = seconds_since(t_loop);

  // Final state: reactions over all nodes (contract keys), node data for the files.
  const double lam_end = r.history.empty() ? 0.0 : r.history.back()["load"].template get<double>();
  r.nodes = n;
  r.reactions.resize(dim * n);
  for (std::size_t k = 0; k < dim * n; ++k) r.reactions[k] = lam_end * s1.F[k];
  summarise_reactions(r, static_cast<int>(dim));
  r.node_kind.resize(n);
  for (std::size_t p = 0; p < n; ++p) r.node_kind[p] = static_cast<int>(model.kind[p]);
  r.pd_nodes = pd_nodes_of(model.kind).size();
  if (budget_steps > 0)
    r.warnings.push_back("switching.max_pd_nodes (" + std::to_string(W.max_pd_nodes) + ") stopped the \"" + switching_scheme_name(W.scheme) +
                         "\" growth at " + std::to_string(budget_steps) + " steps (first at step " + std::to_string(budget_first) + ")" +
                         (W.scheme == SwitchingScheme::e_r ? ": e_r stayed above the target " + short_number(W.e_r_target) + " there (target_met false)"
                                                           : ": FEM nodes above the D2 threshold stayed FEM"));
  if (stuck_steps > 0)
    r.warnings.push_back("switching \"e_r\": no FEM node that may switch next to the largest spurious reactions at " + std::to_string(stuck_steps) +
                         " steps (first at step " + std::to_string(stuck_first) + "): e_r stayed above the target " + short_number(W.e_r_target) +
                         " there (target_met false)");
  if (blocked_total > 0)
    r.warnings.push_back("switching refused " + std::to_string(blocked_total) +
                         " nodes outside the PD-capable core (two horizons inside mesh.core_min/core_max): enlarge the core");
  r.extra["growth_start_step"] = growth_start < 0 ? nlohmann::json(nullptr) : nlohmann::json(growth_start);
  r.extra["seed_step"] = seed_step < 0 ? nlohmann::json(nullptr) : nlohmann::json(seed_step);
  r.extra["critical_stretch"] = P.s0;
  r.extra["broken_bonds"] = broken_pairs;
  r.extra["break_events"] = events;
  r.extra["family_size"] = model.S();
  r.extra["solve_log"] = std::move(solve_log);
  r.extra["switching"] = describe_switching(W);
  if (adaptive) {
    r.extra["switching"]["adaptive_solves"] = adaptive_solves;
    r.extra["switching"]["coupled_steps"] = coupled_steps;
    r.extra["switching"]["budget_steps"] = budget_steps;
    if (W.scheme == SwitchingScheme::e_r) r.extra["switching"]["target_met_steps"] = met_steps;
  }
  r.extra["seed_nodes"] = scene.seed_zone.size();
  if (petsc) cnt.rows_recomputed = s1.sum_over_ranks(cnt.rows_recomputed);  // each rank recomputes its own rows
  r.extra["solver"] = {{"name", s1.backend_name()},
                       {"type", petsc ? "petsc" : iterative ? "iterative" : "direct"},
                       {"update", update_mode_name(P.solver.update)},
                       {"blas", iterative ? std::string("(not used)") : blas_in_use()},
                       {"solves", cnt.solves},
                       {"iterations", cnt.iterations},
                       {"factorizations", cnt.factorizations},
                       {"symbolic_reused", cnt.symbolic_reused},
                       {"gmres_solves", cnt.gmres_solves},
                       {"gmres_iterations", cnt.gmres_iterations},
                       {"lu_updates", cnt.gmres_solves},
                       {"lu_update_iterations", cnt.gmres_iterations},
                       {"woodbury_solves", cnt.woodbury_solves},
                       {"woodbury_columns", cnt.woodbury_columns},
                       {"woodbury_max_rank", cnt.woodbury_max_rank},
                       {"min_capacitance_rcond", cnt.min_capacitance_rcond},
                       {"rows_recomputed", cnt.rows_recomputed},
                       {"min_rcond", cnt.min_rcond},
                       {"worst_residual", cnt.worst_residual},
                       {"refinements", cnt.refinements},
                       {"dofs", dim * n},
                       {"free_dofs", s1.free_dofs()},
                       {"nnz_last", s1.nnz()}};
  if (petsc) {
    r.extra["numerics"] = s1.system_numerics();
    r.extra["numerics"]["row_share"] = s1.row_share();  // the largest rank's non-zeros over the mean, last solve
    if (P.scheme2) {
      r.extra["numerics"]["scheme2"] = s2.system_numerics();  // the post-processing typing's own KSP
      r.extra["numerics"]["scheme2"]["row_share"] = s2.row_share();
    }
  }
  if (!iterative)
    r.extra["numerics"] = solve_numerics(cnt.min_rcond, cnt.worst_residual, cnt.refinements, cnt.max_refinements, P.solver.lu_residual_tol,
                                         kMinRcond);
  r.timings.assemble_s = cnt.assemble_s;
  r.timings.more["reduce_s"] = cnt.reduce_s;
  r.timings.more["analyse_s"] = cnt.analyse_s;
  r.timings.more["factor_s"] = cnt.factor_s;
  r.timings.more["solve_s"] = cnt.solve_s;
  r.timings.more["stretch_check_s"] = check_s;
  r.timings.more["rows_s"] = cnt.rows_s;
  r.timings.more["woodbury_s"] = cnt.woodbury_s;
  r.timings.more["postprocess_s"] = post_s;
  r.timings.more["adaptive_s"] = adaptive_s;
  r.timings.more["steps_s"] = loop_s;
  return std::nullopt;
}

}  // namespace ccmpd::fracture
