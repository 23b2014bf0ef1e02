#pragma once
// The scenes a spec may name: each has its dimension, its own semantic checks and its own run
// function. The parser and run() look scenes up here; the scenes layer fills the table
// (scenes/builtin_scenes.cpp), so nothing below the scenes knows a scene.
#include <string_view>
#include <vector>

#include "core/error.hpp"
#include "core/progress.hpp"
#include "spec/result.hpp"
#include "spec/spec.hpp"

namespace ccmpd {

struct Scene {
  const char* name;
  int dim;
  std::vector<Error> (*check)(const Spec&);          // after the common checks; may be null
  Outcome<Result> (*run)(const Spec&, Progress&);
  /// Peak memory the run will need, in bytes, estimated before anything is allocated; null = the
  /// generic estimate of spec/resources.cpp.
  double (*memory_bytes)(const Spec&) = nullptr;
};

class SceneRegistry {
 public:
  explicit SceneRegistry(std::vector<Scene> scenes) : scenes_(std::move(scenes)) {}
  /// The scene of that name, or null.
  const Scene* find(std::string_view name) const {
    for (const auto& s : scenes_)
      if (name == s.name) return &s;
    return nullptr;
  }
  const std::vector<Scene>& all() const { return scenes_; }

 private:
  std::vector<Scene> scenes_;
};

}  // namespace ccmpd
