#pragma once
// Resource guard: a run whose grid would not fit this machine is refused up front, with the
// estimate, instead of being killed by the OOM killer.
#include <cstddef>
#include <vector>

#include "core/error.hpp"
#include "spec/spec.hpp"

namespace ccmpd {

/// What the machine offers; `this_machine()` reads it, tests pass their own.
struct Resources {
  double memory_bytes = 0.0;  // physical memory usable by one run
};

/// Physical memory of this machine (sysconf), less nothing: the guard compares against it directly.
Resources this_machine();

/// Number of grid nodes the spec implies (as a double: it may not fit an integer).
double grid_nodes(const Spec& spec);

/// Generic estimate: per node, displacements, reactions, kinds and coordinates for each component.
double generic_memory_bytes(const Spec& spec);

/// Empty when the run fits; otherwise one ErrorKind::resource error naming /grid/dx with the estimate.
std::vector<Error> check_resources(const Spec& spec, double estimate_bytes, const Resources& machine);

}  // namespace ccmpd
