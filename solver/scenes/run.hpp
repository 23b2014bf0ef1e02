#pragma once
// The one entry point: the CLI, the service workers and the tests all call run(), on specs parsed
// against the built-in scenes.
#include <nlohmann/json.hpp>

#include <string>

#include "core/error.hpp"
#include "core/progress.hpp"
#include "spec/result.hpp"
#include "spec/spec.hpp"

namespace ccmpd {

/// parse_spec against the built-in scenes (scenes/builtin_scenes.hpp).
Outcome<Spec> parse_spec(const nlohmann::json& doc, ExpressionCheckMemo* memo = nullptr);
/// parse_spec_text against the built-in scenes.
Outcome<Spec> parse_spec_text(const std::string& text);

/// Runs a checked spec to its result. Never throws; failures come back as errors.
Outcome<Result> run(const Spec& spec, Progress& progress);

}  // namespace ccmpd
