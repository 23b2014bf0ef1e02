#pragma once
// Scene plate2d: the 2D plane-stress plate of section 4.2 — Q4 FEM everywhere, linear bond-based PD
// (or, with pd_model.type = "state_based", the LPS rows of models/state_based.hpp) in a rectangular PD
// region, coupled by the rule of laws/coupling.hpp; reactions F = K u for an imposed displacement
// field, the out-of-balance (86), the analytical leading terms (74)/(77), and the per-node
// out-of-balance map. The operator is models/bond_based_2d.hpp, the interface analysis
// scenes/plate2d_interfaces.hpp; docs/plate2d.md.
#include <Eigen/SparseCore>

#include <array>
#include <functional>
#include <vector>

#include "mesh/grid.hpp"
#include "models/bond_based_2d.hpp"
#include "scenes/plate2d_interfaces.hpp"
#include "core/progress.hpp"
#include "spec/result.hpp"
#include "spec/spec.hpp"

namespace ccmpd::plate2d {

/// The model of a checked plate2d spec with correction factor gamma (gamma_auto or pd_model.gamma).
Model model_from_spec(const Spec& spec, double gamma);

std::vector<Error> check(const Spec& spec);
Outcome<Result> run(const Spec& spec, Progress& progress);

/// Peak memory of run(), estimated before allocating (the resource guard of run.cpp): per node u,
/// F, coordinates and the out-of-balance map (2 doubles each), kinds; state-based adds the bond
/// state (one byte per family member), weighted volume and dilatation.
double memory_bytes(const Spec& spec);

}  // namespace ccmpd::plate2d
