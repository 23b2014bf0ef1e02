#pragma once
// JSON Pointer (RFC 6901) tokens: every pointer an error names is built from escaped tokens.
#include <string>
#include <string_view>

namespace ccmpd {

/// One reference token escaped for a JSON Pointer: "~" -> "~0", "/" -> "~1" (in that order, so that
/// "~1" in a key stays distinguishable from "/").
inline std::string escape_pointer_token(std::string_view token) {
  std::string out;
  out.reserve(token.size());
  for (const char ch : token) {
    if (ch == '~') out += "~0";
    else if (ch == '/') out += "~1";
    else out += ch;
  }
  return out;
}

}  // namespace ccmpd
