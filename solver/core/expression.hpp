#pragma once
// Displacement fields given as muparser expressions of x, y, z and named parameters.
#include <array>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "core/error.hpp"

namespace mu {
class Parser;
}

namespace ccmpd {

/// A vector field u(x) with one muparser expression per component. Evaluation is not thread-safe:
/// give each thread its own copy (`clone`).
class ExpressionField {
 public:
  /// Compiles the expressions; errors point at `pointer_prefix`/k (e.g. "/displacement/u/0") or at
  /// the offending parameter under "/displacement/params".
  static Outcome<ExpressionField> compile(const std::vector<std::string>& expressions,
                                          const std::map<std::string, double>& params,
                                          const std::string& pointer_prefix = "/displacement/u",
                                          const std::string& params_pointer = "/displacement/params");

  ExpressionField(ExpressionField&&) noexcept;
  ExpressionField& operator=(ExpressionField&&) noexcept;
  ~ExpressionField();

  ExpressionField clone() const;
  int components() const { return static_cast<int>(expressions_.size()); }

  /// Component k at the point (x, y, z).
  double value(int k, double x, double y = 0.0, double z = 0.0) const;

  /// d^order u_k / d x_axis^order at a point by a central finite-difference stencil with step h
  /// (order 1..3; see docs/architecture.md for the stencils and their accuracy).
  double derivative(int k, int axis, int order, const std::array<double, 3>& at, double h) const;

  /// Mixed second derivative d^2 u_k / dx_a dx_b (a != b), 4-point central stencil, step h.
  double mixed_second(int k, int a, int b, const std::array<double, 3>& at, double h) const;

 private:
  ExpressionField() = default;
  std::vector<std::string> expressions_;
  std::map<std::string, double> params_;
  struct Compiled;
  std::unique_ptr<Compiled> compiled_;
};

}  // namespace ccmpd
