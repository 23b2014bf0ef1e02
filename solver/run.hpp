#pragma once
// The one entry point: the CLI, the service workers and the tests all call run().
#include "error.hpp"
#include "progress.hpp"
#include "result.hpp"
#include "spec.hpp"

namespace ccmpd {

/// Runs a checked spec to its result. Never throws; failures come back as errors.
Outcome<Result> run(const Spec& spec, Progress& progress);

}  // namespace ccmpd
