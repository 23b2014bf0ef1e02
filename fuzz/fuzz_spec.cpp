// libFuzzer target: the spec boundary (JSON parse, schema, semantic checks) and the expression
// evaluator must never crash, hang or leak on any input; they answer with errors.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "core/expression.hpp"
#include "scenes/run.hpp"
#include "spec/spec.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  auto spec = ccmpd::parse_spec_text(text);
  if (spec) {
    // A valid spec's field must evaluate (possibly to NaN) without crashing.
    auto field = ccmpd::ExpressionField::compile(spec->displacement.u, spec->displacement.params);
    if (field)
      for (int k = 0; k < field->components(); ++k) (void)field->value(k, 0.5, 0.25, 0.125);
  } else if (spec.errors().empty()) {
    __builtin_trap();  // a rejection must say why
  }
  // The raw bytes as one expression with a parameter, evaluated at a few points.
  if (size < 512) {
    auto field = ccmpd::ExpressionField::compile({text}, {{"a", 1.5}});
    if (field)
      for (double x : {-1.0, 0.0, 2.5}) (void)field->value(0, x, x, x);
  }
  return 0;
}
