#pragma once
// The figures of a crack run's trade-off between the out-of-balance error and its cost, computed once
// from the run's result document (its per-step history, growth_start_step and switching block): the
// job summary stores them (jobs/attempt.cpp) and the study report reads them, or computes them from
// the stored result where an older summary lacks them.
#include <nlohmann/json.hpp>

namespace ccmpd::server {

using nlohmann::json;

/// The history key of the run's own typing for a switching scheme name: "scheme1" -> "scheme1",
/// "e_r" -> "adaptive", "d2" -> "d2" (the driver's keys of the records' e_r objects).
std::string run_typing_key(const std::string& scheme);

/// e_r of (89)/(91) after cracking per typing, over the records from the first broken bond on
/// (growth_start_step; from the history's broken_bonds where the result lacks it) to the end:
///   {"scheme": "e_r", "typing": "adaptive", "e_r_target"?, "d2_threshold"?, "from_step": 35 | null,
///    "steps": 26, "adaptive_solves"?, "coupled_steps"?, "target_met_steps"?, "budget_steps"?,
///    "typings": {"scheme1": {"mean", "max", "max_step", "steps", "pd_nodes"}, "scheme2": {...}, ...}}
/// pd_nodes is the last record's count of that typing (pd_nodes for the run's own typing,
/// pd_nodes_<typing> for the post-processing ones); mean and max are null where no record after
/// cracking has a finite value (a run whose bonds never broke: from_step null, steps 0). Null for a
/// result without a per-step history of e_r objects (bar1d, plate2d).
json crack_figures(const json& result);

}  // namespace ccmpd::server
