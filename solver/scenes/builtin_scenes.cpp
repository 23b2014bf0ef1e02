#include "scenes/builtin_scenes.hpp"

#include "scenes/bar1d.hpp"
#include "scenes/brokenshire.hpp"
#include "scenes/plate2d.hpp"
#include "scenes/three_point_bending.hpp"

namespace ccmpd {

const SceneRegistry& builtin_scenes() {
  static const SceneRegistry table({
      {"bar1d", 1, &bar1d::check, &bar1d::run},
      {"plate2d", 2, &plate2d::check, &plate2d::run, &plate2d::memory_bytes},
      {"three_point_bending", 2, &three_point_bending::check, &three_point_bending::run, &three_point_bending::memory_bytes},
      {"brokenshire", 3, &brokenshire::check, &brokenshire::run},
  });
  return table;
}

}  // namespace ccmpd
