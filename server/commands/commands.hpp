#pragma once
// `ccmpd serve` and `ccmpd study`, registered into the CLI by cli/main.cpp.
#include <memory>

namespace CLI {
class App;
}

namespace ccmpd::server {

class ServiceCommands {
 public:
  virtual ~ServiceCommands() = default;
  /// True when the parsed command line chose one of these subcommands.
  virtual bool selected() const = 0;
  /// Runs it; returns the exit code (0 ok, 1 failed, 2 invalid input, 3 refused).
  virtual int run() = 0;
};

std::unique_ptr<ServiceCommands> register_service_commands(CLI::App& app);

}  // namespace ccmpd::server
