#pragma once
// The scene table: each scene has its own semantic checks and its own run function.
#include <string_view>
#include <vector>

#include "error.hpp"
#include "progress.hpp"
#include "result.hpp"
#include "spec.hpp"

namespace ccmpd {

struct Scene {
  const char* name;
  int dim;
  std::vector<Error> (*check)(const Spec&);          // after the common checks; may be null
  Outcome<Result> (*run)(const Spec&, Progress&);
  /// Peak memory the run will need, in bytes, estimated before anything is allocated; null = the
  /// generic estimate of solver/resources.cpp.
  double (*memory_bytes)(const Spec&) = nullptr;
};

/// The scene of that name, or null.
const Scene* find_scene(std::string_view name);
const std::vector<Scene>& all_scenes();

}  // namespace ccmpd
