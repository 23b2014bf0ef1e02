#pragma once
// Whole-file reads of the service's small files (task specs, results, tokens, suites). Writes go
// through write_file_atomic (core/atomic_file.hpp).
#include <cstring>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>

namespace ccmpd::server {

/// The file's bytes, or nullopt when it cannot be opened.
inline std::optional<std::string> read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::stringstream buf;
  buf << in.rdbuf();
  return buf.str();
}

/// strerror's text and the errno name (glibc): "No space left on device (ENOSPC)".
inline std::string errno_text(int err) {
  const char* name = ::strerrorname_np(err);
  return std::string(std::strerror(err)) + (name ? std::string(" (") + name + ")" : std::string());
}

/// The file's bytes, or "" when it cannot be opened (for optional files: a missing one reads empty).
inline std::string read_text(const std::string& path) { return read_file(path).value_or(std::string()); }

}  // namespace ccmpd::server
