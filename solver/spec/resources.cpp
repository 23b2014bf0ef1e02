#include "spec/resources.hpp"

#include <unistd.h>

#include <cmath>
#include <cstdio>

namespace ccmpd {

Resources this_machine() {
  const long pages = ::sysconf(_SC_PHYS_PAGES);
  const long page = ::sysconf(_SC_PAGE_SIZE);
  Resources r;
  r.memory_bytes = pages > 0 && page > 0 ? static_cast<double>(pages) * static_cast<double>(page) : 0.0;
  return r;
}

double grid_nodes(const Spec& spec) {
  double n = 1.0;
  for (double L : spec.size) n *= std::floor(L / spec.dx + 1e-9) + 1.0;
  return n;
}

double generic_memory_bytes(const Spec& spec) {
  // u, F, coordinates (8 bytes per component each) and the node kind, plus a copy for the output.
  return grid_nodes(spec) * (2.0 * (3.0 * 8.0 * spec.dim) + 8.0);
}

std::vector<Error> check_resources(const Spec& spec, double estimate_bytes, const Resources& machine) {
  if (machine.memory_bytes <= 0.0 || estimate_bytes <= 0.9 * machine.memory_bytes) return {};
  char msg[256];
  std::snprintf(msg, sizeof msg,
                "the run would need about %.3g GB (%.3g grid nodes) but this machine has %.3g GB: refused before "
                "allocating; use a coarser grid.dx or a smaller domain",
                estimate_bytes / 1e9, grid_nodes(spec), machine.memory_bytes / 1e9);
  return {Error{"/grid/dx", msg, ErrorKind::resource}};
}

}  // namespace ccmpd
