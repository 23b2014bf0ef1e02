#include "core/error.hpp"

#include <cstdio>

namespace ccmpd {

const char* kind_name(ErrorKind kind) {
  switch (kind) {
    case ErrorKind::invalid_spec: return "invalid_spec";
    case ErrorKind::resource: return "resource";
    case ErrorKind::numerical: return "numerical";
    case ErrorKind::io: return "io";
    case ErrorKind::cancelled: return "cancelled";
    case ErrorKind::internal: return "internal";
  }
  return "internal";
}

int exit_code(ErrorKind kind) {
  switch (kind) {
    case ErrorKind::invalid_spec: return 2;
    case ErrorKind::resource: return 3;
    case ErrorKind::numerical:
    case ErrorKind::io:
    case ErrorKind::cancelled:
    case ErrorKind::internal: return 1;
  }
  return 1;
}

int http_status(ErrorKind kind) {
  switch (kind) {
    case ErrorKind::invalid_spec: return 422;
    case ErrorKind::resource: return 409;
    case ErrorKind::numerical:
    case ErrorKind::io:
    case ErrorKind::cancelled:
    case ErrorKind::internal: return 500;
  }
  return 500;
}

std::string format_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

std::string format_errors(const std::vector<Error>& errors) {
  std::string out;
  for (const auto& e : errors) {
    out += (e.pointer.empty() ? std::string("(spec)") : e.pointer) + ": " + e.reason + "\n";
  }
  return out;
}

}  // namespace ccmpd
