#pragma once
// Errors are values at the engine's public boundary (no exceptions cross it).
#include <string>
#include <utility>
#include <variant>
#include <vector>

namespace ccmpd {

enum class ErrorKind {
  invalid_spec,  // the spec breaks the schema or a semantic rule (exit 2, HTTP 422)
  resource,      // refused up front: the run would not fit this machine, the data directory is in
                 // use, a study is not finished yet (exit 3, HTTP 409)
  numerical,     // the numerics failed (singular matrix, NaN, no convergence)
  io,            // reading or writing files failed
  cancelled,     // the caller asked to stop
  internal,
};

/// One problem, located by a JSON Pointer (RFC 6901) into the spec, e.g. "/grid/dx".
struct Error {
  std::string pointer;
  std::string reason;
  ErrorKind kind = ErrorKind::invalid_spec;
};

/// "pointer: reason" lines, one per error.
std::string format_errors(const std::vector<Error>& errors);
const char* kind_name(ErrorKind kind);

/// The exit status of `ccmpd run` / `validate` / `study` / `serve` failing with an error of this kind
/// (0 is success): invalid_spec 2, resource 3, everything else (numerical, io, cancelled, internal) 1.
/// The job workers read a child's exit status back with the same map.
int exit_code(ErrorKind kind);

/// The HTTP status of a request refused with an error of this kind: invalid_spec 422, resource 409
/// (the request conflicts with what the store holds), everything else 500.
int http_status(ErrorKind kind);

/// A number for messages: shortest form with up to 10 significant digits (30, not 30.000000).
std::string format_number(double v);

/// Either a value or a non-empty list of errors.
template <class T>
class Outcome {
 public:
  Outcome(T value) : state_(std::move(value)) {}
  Outcome(Error error) : state_(std::vector<Error>{std::move(error)}) {}
  Outcome(std::vector<Error> errors) : state_(std::move(errors)) {}

  bool ok() const { return std::holds_alternative<T>(state_); }
  explicit operator bool() const { return ok(); }
  T& value() { return std::get<T>(state_); }
  const T& value() const { return std::get<T>(state_); }
  T& operator*() { return value(); }
  const T& operator*() const { return value(); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  const std::vector<Error>& errors() const { return std::get<std::vector<Error>>(state_); }

 private:
  std::variant<T, std::vector<Error>> state_;
};

}  // namespace ccmpd
