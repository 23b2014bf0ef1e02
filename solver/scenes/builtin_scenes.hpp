#pragma once
// The scenes of this build: bar1d, plate2d, three_point_bending, brokenshire.
#include <string_view>

#include "spec/scene_registry.hpp"

namespace ccmpd {

/// The table of the built-in scenes (immutable).
const SceneRegistry& builtin_scenes();

/// builtin_scenes().find(name).
inline const Scene* find_scene(std::string_view name) { return builtin_scenes().find(name); }

}  // namespace ccmpd
