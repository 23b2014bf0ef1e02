#pragma once
// The spec: a JSON document checked at the boundary (schema, then semantics) and turned into typed
// values. Keys and meanings follow the spec contract (schemas/spec.schema.json); `doc` keeps the resolved document (defaults
// filled in), which is what results store and hash.
#include <nlohmann/json.hpp>

#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "core/error.hpp"

namespace ccmpd {

class SceneRegistry;

enum class PdModelType { bond_based, state_based };

struct Material {
  double E = 1.0;
  double nu = 0.0;
  double thickness = 1.0;  // 2D plane stress; the 1D bar has A = 1
  /// material.E_pd: Young's modulus the PD micromodulus is calibrated to (bar1d, plate2d
  /// bond-based); empty = E. A FEM/PD modulus mismatch (docs/stability.md).
  std::optional<double> E_pd;
};

struct PdModel {
  PdModelType type = PdModelType::bond_based;
  double alpha = 1.0;                 // micromodulus exponent
  std::optional<double> gamma;        // 2D bond-based correction (B.39); empty = "auto"
};

struct Displacement {
  std::vector<std::string> u;         // one muparser expression per component
  std::map<std::string, double> params;
};

struct Spec {
  nlohmann::json doc;                 // resolved document (defaults filled in)
  std::string scene;
  int dim = 1;
  std::vector<double> size;           // domain [0, size[k]] per axis
  double dx = 0.0;
  double horizon = 0.0;               // delta
  double m = 0.0;                     // delta / dx
  std::vector<double> pd_min, pd_max; // empty when the scene has no fixed PD region
  bool pd_allow_boundary = false;     // pd_region.allow_boundary: the PD region may touch the domain ends (bar1d)
  Material material;
  PdModel pd_model;
  Displacement displacement;
};

/// Remembers what compiling a set of displacement expressions with their parameters gave, for
/// checking many specs that share them (the points of a study sweep something else): muparser's
/// compile is most of the time of a check. Thread-safe; one per batch of specs.
class ExpressionCheckMemo {
 public:
  /// The errors of ExpressionField::compile(u, params): computed once per distinct (u, params).
  std::vector<Error> errors(const std::vector<std::string>& u, const std::map<std::string, double>& params);
  std::size_t compiled() const;  // distinct (u, params) compiled so far

 private:
  mutable std::mutex mutex_;
  std::map<std::string, std::vector<Error>> seen_;
};

/// Parses and checks a spec document: JSON Schema (schemas/spec.schema.json), then the common and
/// scene-specific semantic rules of the scene it names in `scenes`. Every error names its JSON Pointer.
/// With `memo`, equal displacement expressions are compiled once across calls (same errors).
Outcome<Spec> parse_spec(const nlohmann::json& doc, const SceneRegistry& scenes, ExpressionCheckMemo* memo = nullptr);

/// Parses JSON text without throwing. A syntax error, or a number that overflows a double (1e999),
/// is one error naming the JSON Pointer of the value where parsing stopped ("" at the top level).
/// A document nested deeper than 64 arrays/objects is refused before parsing, naming the pointer
/// of the container at depth 64 (no request or spec file can exhaust the stack).
Outcome<nlohmann::json> parse_json_text(const std::string& text);

/// Parses text first (a JSON error is reported as parse_json_text does).
Outcome<Spec> parse_spec_text(const std::string& text, const SceneRegistry& scenes);

/// Schema errors only (used by parse_spec and by the service for fast 400/422 answers).
std::vector<Error> schema_errors(const nlohmann::json& doc);

/// The embedded JSON Schema document.
const nlohmann::json& spec_schema();

/// Canonical text of a JSON document: keys sorted, numbers in shortest round-trip form.
std::string canonical_dump(const nlohmann::json& doc);

/// Lower-case hex SHA-256 (OpenSSL).
std::string sha256_hex(const std::string& bytes);

/// SHA-256 of the canonical resolved spec.
std::string spec_hash(const Spec& spec);

/// Project version and git commit of this build.
const char* code_version();

}  // namespace ccmpd
