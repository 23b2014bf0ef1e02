#include "scenes/run.hpp"

#include <exception>
#include <new>

#include "spec/resources.hpp"
#include "scenes/builtin_scenes.hpp"

namespace ccmpd {

Outcome<Spec> parse_spec(const nlohmann::json& doc, ExpressionCheckMemo* memo) { return parse_spec(doc, builtin_scenes(), memo); }

Outcome<Spec> parse_spec_text(const std::string& text) { return parse_spec_text(text, builtin_scenes()); }

Outcome<Result> run(const Spec& spec, Progress& progress) {
  const Scene* scene = find_scene(spec.scene);
  if (scene == nullptr) return Error{"/scene", "unknown scene '" + spec.scene + "'"};
  if (scene->run == nullptr) return Error{"/scene", "scene '" + spec.scene + "' is not available in this build"};
  const double estimate = scene->memory_bytes != nullptr ? scene->memory_bytes(spec) : generic_memory_bytes(spec);
  if (auto refused = check_resources(spec, estimate, this_machine()); !refused.empty()) return refused;
  try {
    auto out = scene->run(spec, progress);
    if (out && !all_finite(to_json(*out, spec))) {
      return Error{"", "the run produced a non-finite number (NaN or inf); no result is reported", ErrorKind::numerical};
    }
    return out;
  } catch (const std::bad_alloc&) {
    return Error{"", "out of memory", ErrorKind::resource};
  } catch (const std::exception& e) {
    return Error{"", std::string("internal error: ") + e.what(), ErrorKind::internal};
  }
}

}  // namespace ccmpd
