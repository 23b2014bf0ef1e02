#pragma once
// Durable whole-file writes: every file the project writes (run outputs, results, Slurm task files,
// reports, the port file) goes through here, so that a reader sees either the old file or all of the
// new one, and a file that was reported written survives a crash.
#include <string>
#include <string_view>

#include "core/error.hpp"

namespace ccmpd {

/// A temporary name beside path, unique to this process and call: "PATH.tmp.PID.N".
std::string temporary_name(const std::string& path);

/// Puts an already written temporary file into place: fsync tmp, rename it to path, fsync path's
/// directory. On failure tmp is removed and the error (kind io) names the step and errno's text.
Outcome<bool> commit_file(const std::string& tmp, const std::string& path);

/// Writes text to path atomically: a temporary name in the same directory, fsync, rename, fsync of
/// the directory (commit_file). The directory must exist. Errors are kind io, with errno's text.
Outcome<bool> write_file_atomic(const std::string& path, std::string_view text);

}  // namespace ccmpd
