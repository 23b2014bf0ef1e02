#pragma once
// `ccmpd baseline`, `ccmpd compare`, `ccmpd snapshot`, `ccmpd nightly` and `ccmpd slurm-task`,
// registered into the CLI by cli/main.cpp. See docs/nightly.md.
#include <memory>

#include "commands/commands.hpp"

namespace ccmpd::server {

std::unique_ptr<ServiceCommands> register_nightly_commands(CLI::App& app);

}  // namespace ccmpd::server
