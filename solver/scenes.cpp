#include "scenes.hpp"

#include "bar1d.hpp"
#include "brokenshire.hpp"
#include "plate2d.hpp"
#include "three_point_bending.hpp"

namespace ccmpd {

const std::vector<Scene>& all_scenes() {
  static const std::vector<Scene> table = {
      {"bar1d", 1, &bar1d::check, &bar1d::run},
      {"plate2d", 2, &plate2d::check, &plate2d::run, &plate2d::memory_bytes},
      {"three_point_bending", 2, &three_point_bending::check, &three_point_bending::run, &three_point_bending::memory_bytes},
      {"brokenshire", 3, &brokenshire::check, &brokenshire::run},
  };
  return table;
}

const Scene* find_scene(std::string_view name) {
  for (const auto& s : all_scenes())
    if (name == s.name) return &s;
  return nullptr;
}

}  // namespace ccmpd
