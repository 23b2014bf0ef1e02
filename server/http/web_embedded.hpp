#pragma once
// Files embedded at build time (server/web.cmake): web-static/ and the example specs of jobs/.
#include <cstddef>

namespace ccmpd::server::embedded {

struct File {
  const char* path;            // relative to web-static/ (web_files) or to the source root (example_files)
  const unsigned char* data;
  std::size_t size;
};

/// Both tables end with {nullptr, nullptr, 0}.
extern const File web_files[];
extern const File example_files[];

}  // namespace ccmpd::server::embedded
