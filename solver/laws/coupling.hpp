#pragma once
// THE coupling rule of the CCM-PD model, in one place.
//
/// Ongaro et al. 2021, section 2, system (7): "equilibrium equations of FEM nodes contain only terms
/// coming from the FEM approach while equilibrium equations of PD nodes include only terms derived
/// from the PD formulation." An element scatters only into the rows of its FEM nodes; a bond (or a
/// state-based force) scatters only into the rows of PD nodes. Columns are never filtered: a FEM
/// node in a PD family takes part through its displacement, and a PD node at an element corner
/// through its displacement.
#include "mesh/grid.hpp"

namespace ccmpd {

/// May an element (FEM) term enter the equilibrium row of a node of this kind?
constexpr bool fem_term_enters_row(NodeKind row) { return row == NodeKind::fem; }

/// May a peridynamic term enter the equilibrium row of a node of this kind?
constexpr bool pd_term_enters_row(NodeKind row) { return row == NodeKind::pd; }

}  // namespace ccmpd
