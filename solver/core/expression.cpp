#include "core/expression.hpp"

#include <muParser.h>

#include <algorithm>
#include <cmath>
#include <regex>

namespace ccmpd {

struct ExpressionField::Compiled {
  // muparser binds variables by address: the storage lives beside the parsers.
  double x = 0, y = 0, z = 0;
  std::map<std::string, double> param_storage;
  std::vector<mu::Parser> parsers;
};

namespace {

bool valid_identifier(const std::string& name) {
  static const std::regex ident("[A-Za-z_][A-Za-z0-9_]*");
  return std::regex_match(name, ident);
}

}  // namespace

ExpressionField::ExpressionField(ExpressionField&&) noexcept = default;
ExpressionField& ExpressionField::operator=(ExpressionField&&) noexcept = default;
ExpressionField::~ExpressionField() = default;

Outcome<ExpressionField> ExpressionField::compile(const std::vector<std::string>& expressions,
                                                  const std::map<std::string, double>& params,
                                                  const std::string& pointer_prefix,
                                                  const std::string& params_pointer) {
  std::vector<Error> errors;
  for (const auto& [name, value] : params) {
    if (!valid_identifier(name)) {
      errors.push_back({params_pointer + "/" + name, "parameter names must be identifiers ([A-Za-z_][A-Za-z0-9_]*)"});
    } else if (name == "x" || name == "y" || name == "z") {
      errors.push_back({params_pointer + "/" + name, "'" + name + "' is a coordinate and cannot be a parameter"});
    } else if (!std::isfinite(value)) {
      errors.push_back({params_pointer + "/" + name, "must be a finite number"});
    }
  }
  if (!errors.empty()) return errors;

  ExpressionField field;
  field.expressions_ = expressions;
  field.params_ = params;
  field.compiled_ = std::make_unique<Compiled>();
  Compiled& c = *field.compiled_;
  c.param_storage = params;
  for (std::size_t k = 0; k < expressions.size(); ++k) {
    c.parsers.emplace_back();
    mu::Parser& p = c.parsers.back();
    // muparser reads a C string: an embedded NUL would silently cut the expression short.
    if (std::any_of(expressions[k].begin(), expressions[k].end(), [](char ch) { return ch >= 0 && ch < 0x20 && ch != '\t'; })) {
      errors.push_back({pointer_prefix + "/" + std::to_string(k), "the expression contains a control character"});
      continue;
    }
    try {
      p.DefineVar("x", &c.x);
      p.DefineVar("y", &c.y);
      p.DefineVar("z", &c.z);
      for (auto& [name, value] : c.param_storage) p.DefineVar(name, &value);
      p.SetExpr(expressions[k]);
      // muparser parses lazily: evaluate once so that syntax and unknown names surface here.
      (void)p.Eval();
      if (p.GetNumResults() != 1) {
        errors.push_back({pointer_prefix + "/" + std::to_string(k), "the expression must give exactly one value"});
      }
    } catch (const mu::Parser::exception_type& e) {
      errors.push_back({pointer_prefix + "/" + std::to_string(k),
                        "expression does not parse: " + e.GetMsg() + " (at position " + std::to_string(e.GetPos()) + ")"});
    }
  }
  if (!errors.empty()) return errors;
  return field;
}

ExpressionField ExpressionField::clone() const {
  auto copy = compile(expressions_, params_);
  return std::move(copy.value());  // these expressions compiled once already
}

double ExpressionField::value(int k, double x, double y, double z) const {
  Compiled& c = *compiled_;
  c.x = x;
  c.y = y;
  c.z = z;
  return c.parsers[static_cast<std::size_t>(k)].Eval();
}

double ExpressionField::derivative(int k, int axis, int order, const std::array<double, 3>& at, double h) const {
  auto f = [&](double s) {
    std::array<double, 3> p = at;
    p[static_cast<std::size_t>(axis)] += s * h;
    return value(k, p[0], p[1], p[2]);
  };
  // Central stencils of 4th order in h; all are exact for polynomials of degree order + 4.
  switch (order) {
    case 1: return (f(-2) - 8 * f(-1) + 8 * f(1) - f(2)) / (12 * h);
    case 2: return (-f(-2) + 16 * f(-1) - 30 * f(0) + 16 * f(1) - f(2)) / (12 * h * h);
    case 3: return (f(-3) - 8 * f(-2) + 13 * f(-1) - 13 * f(1) + 8 * f(2) - f(3)) / (8 * h * h * h);
    default: return std::nan("");
  }
}

double ExpressionField::mixed_second(int k, int a, int b, const std::array<double, 3>& at, double h) const {
  auto f = [&](double sa, double sb) {
    std::array<double, 3> p = at;
    p[static_cast<std::size_t>(a)] += sa * h;
    p[static_cast<std::size_t>(b)] += sb * h;
    return value(k, p[0], p[1], p[2]);
  };
  return (f(1, 1) - f(1, -1) - f(-1, 1) + f(-1, -1)) / (4 * h * h);
}

}  // namespace ccmpd
