#include "spec/spec.hpp"

#include <openssl/evp.h>
#include <valijson/adapters/nlohmann_json_adapter.hpp>
#include <valijson/schema.hpp>
#include <valijson/schema_parser.hpp>
#include <valijson/validator.hpp>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <string_view>

#include "ccmpd_generated.hpp"
#include "core/expression.hpp"
#include "core/json_pointer.hpp"
#include "spec/scene_registry.hpp"

namespace ccmpd {

using nlohmann::json;

const char* code_version() { return generated::code_version; }

const json& spec_schema() {
  static const json schema = json::parse(generated::spec_schema);  // immutable after first use
  return schema;
}

namespace {

// valijson reports locations as {"<root>", "[grid]", "[dx]", "[0]"}; turn them into a JSON Pointer.
std::string to_pointer(const std::vector<std::string>& context) {
  std::string ptr;
  for (const auto& part : context) {
    if (part == "<root>") continue;
    std::string token = part;
    if (token.size() >= 2 && token.front() == '[' && token.back() == ']') token = token.substr(1, token.size() - 2);
    if (token.size() >= 2 && token.front() == '"' && token.back() == '"') token = token.substr(1, token.size() - 2);
    ptr += "/" + escape_pointer_token(token);
  }
  return ptr;
}

const valijson::Schema& compiled_schema() {
  static const std::unique_ptr<valijson::Schema> schema = [] {
    auto s = std::make_unique<valijson::Schema>();
    valijson::SchemaParser parser(valijson::SchemaParser::kDraft7);
    valijson::adapters::NlohmannJsonAdapter adapter(spec_schema());
    parser.populateSchema(adapter, *s);
    return s;
  }();
  return *schema;
}

// Adds the key a required-property message names, so that "/grid/dx" is reported, not "/grid".
std::string refine_pointer(const std::string& pointer, const std::string& description) {
  std::string marker = "Missing required property '";
  auto pos = description.find(marker);
  if (pos == std::string::npos) {
    marker = "'properties' or 'additionalProperties' constraints: '";
    pos = description.find(marker);
  }
  if (pos == std::string::npos) return pointer;
  auto start = pos + marker.size();
  auto end = description.rfind('\'');
  if (end == std::string::npos || end < start) return pointer;
  return pointer + "/" + escape_pointer_token(std::string_view(description).substr(start, end - start));
}

}  // namespace

std::vector<Error> schema_errors(const json& doc) {
  valijson::Validator validator(valijson::Validator::kStrongTypes);
  valijson::ValidationResults results;
  valijson::adapters::NlohmannJsonAdapter adapter(doc);
  std::vector<Error> errors;
  if (validator.validate(compiled_schema(), adapter, &results)) return errors;
  valijson::ValidationResults::Error e;
  std::vector<Error> all;
  while (results.popError(e)) {
    std::string reason = e.description;
    if (reason.find("additionalProperties' constraints") != std::string::npos) reason = "unknown key (not in the spec schema)";
    all.push_back({refine_pointer(to_pointer(e.context), e.description), reason});
  }
  // valijson reports an error and then each enclosing schema that failed because of it: keep the
  // deepest location of each chain, drop the "failed to validate against ... schema" wrappers.
  for (const auto& err : all) {
    bool wrapper = err.reason.find("Failed to validate against") != std::string::npos ||
                   err.reason.find("failed to validate") != std::string::npos;
    if (wrapper) continue;
    bool duplicate = false;
    for (const auto& kept : errors) duplicate = duplicate || (kept.pointer == err.pointer && kept.reason == err.reason);
    if (!duplicate) errors.push_back(err);
  }
  if (errors.empty() && !all.empty()) errors.push_back(all.front());
  return errors;
}

std::string canonical_dump(const json& doc) {
  // nlohmann::json keeps object keys sorted (std::map) and prints doubles in shortest round-trip form.
  return doc.dump();
}

std::string sha256_hex(const std::string& bytes) {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_Digest(bytes.data(), bytes.size(), digest, &len, EVP_sha256(), nullptr);
  std::string hex;
  char buf[3];
  for (unsigned int i = 0; i < len; ++i) {
    std::snprintf(buf, sizeof buf, "%02x", digest[i]);
    hex += buf;
  }
  return hex;
}

std::string spec_hash(const Spec& spec) { return sha256_hex(canonical_dump(spec.doc)); }

namespace {

std::vector<double> numbers(const json& array) {
  std::vector<double> out;
  for (const auto& v : array) out.push_back(v.get<double>());
  return out;
}

// Rules every scene shares: dimensions agree, exactly one of horizon and m, the expressions parse.
void check_common(Spec& spec, const Scene& scene, std::vector<Error>& errors, ExpressionCheckMemo* memo) {
  const json& d = spec.doc;
  spec.dim = scene.dim;
  const json& grid = d["grid"];
  if (scene.dim == 1) {
    if (grid.contains("length")) spec.size = {grid["length"].get<double>()};
    if (grid.contains("size")) errors.push_back({"/grid/size", "a 1D scene takes grid.length, not grid.size"});
  } else {
    if (grid.contains("length")) errors.push_back({"/grid/length", "a " + std::to_string(scene.dim) + "D scene takes grid.size, not grid.length"});
    if (grid.contains("size")) {
      spec.size = numbers(grid["size"]);
      if (static_cast<int>(spec.size.size()) != scene.dim)
        errors.push_back({"/grid/size", "must have " + std::to_string(scene.dim) + " entries for scene " + spec.scene});
    }
  }
  spec.dx = grid["dx"].get<double>();

  const bool has_h = d.contains("horizon"), has_m = d.contains("m");
  if (has_h == has_m) {
    errors.push_back({has_h ? "/m" : "/horizon", has_h ? "give exactly one of horizon and m, not both"
                                                        : "give exactly one of horizon and m (neither is given)"});
  } else if (has_h) {
    spec.horizon = d["horizon"].get<double>();
    spec.m = spec.horizon / spec.dx;
  } else {
    spec.m = d["m"].get<double>();
    spec.horizon = spec.m * spec.dx;
  }
  if ((has_h != has_m) && spec.m < 1.0 - 1e-9) {
    errors.push_back({has_h ? "/horizon" : "/m", "m = horizon/dx = " + format_number(spec.m) + " must be at least 1"});
  }
  for (std::size_t k = 0; k < spec.size.size(); ++k) {
    if (spec.dx > spec.size[k]) {
      errors.push_back({"/grid/dx", "larger than the domain along axis " + std::to_string(k)});
    }
    // Near-duplicate nodes (docs/stability.md): beyond 2^52 cells per axis neighbouring coordinates
    // i dx and (i + 1) dx round to the same double.
    if (spec.size[k] / spec.dx >= 4503599627370496.0) {
      errors.push_back({"/grid/dx", "L/dx = " + format_number(spec.size[k] / spec.dx) + " along axis " + std::to_string(k) +
                                        " reaches 2^52: neighbouring node coordinates collide in double precision"});
    }
  }

  const json& mat = d["material"];
  spec.material.E = mat["E"].get<double>();
  spec.material.nu = mat.value("nu", 0.0);
  spec.material.thickness = mat.value("thickness", 1.0);
  if (mat.contains("E_pd")) {
    spec.material.E_pd = mat["E_pd"].get<double>();
    const bool bond_based = !d.contains("pd_model") || d["pd_model"].value("type", std::string("bond_based")) == "bond_based";
    if (!(spec.scene == "bar1d" || (spec.scene == "plate2d" && bond_based)))
      errors.push_back({"/material/E_pd", "a separate PD modulus is implemented for bar1d and bond-based plate2d only"});
  }

  // More than one rank needs the distributed backend; the others run on one process.
  if (d.contains("resources") && d["resources"].value("ranks", 1) > 1 &&
      !(d.contains("solver") && d["solver"].value("type", std::string()) == "petsc"))
    errors.push_back({"/resources/ranks", "more than one MPI rank needs solver.type \"petsc\" (the other backends run on one process)"});

  const json& pdm = d.contains("pd_model") ? d["pd_model"] : json::object();
  spec.pd_model.type = pdm.value("type", std::string("bond_based")) == "state_based" ? PdModelType::state_based
                                                                                     : PdModelType::bond_based;
  spec.pd_model.alpha = pdm.value("alpha", scene.dim == 1 ? 1.0 : 3.0);
  if (pdm.contains("gamma") && pdm["gamma"].is_number()) spec.pd_model.gamma = pdm["gamma"].get<double>();
  const double alpha_limit = scene.dim == 1 ? 3.0 : (scene.dim == 2 ? 6.0 : 7.0);
  if (spec.pd_model.alpha >= alpha_limit) {
    errors.push_back({"/pd_model/alpha", "must be below " + std::to_string(static_cast<int>(alpha_limit)) +
                                             " in " + std::to_string(scene.dim) + "D (the micromodulus constant (A.12)/(A.31) diverges)"});
  }

  if (d.contains("pd_region")) {
    spec.pd_min = numbers(d["pd_region"]["min"]);
    spec.pd_max = numbers(d["pd_region"]["max"]);
    spec.pd_allow_boundary = d["pd_region"].value("allow_boundary", false);
    if (spec.pd_allow_boundary && spec.scene != "bar1d")
      errors.push_back({"/pd_region/allow_boundary", "a PD region touching the domain boundary is implemented for bar1d only"});
    // Near-duplicate interface (docs/stability.md): a bound closer to a node than 1e-6 dx but outside
    // the 1e-9 dx tolerance makes that node's kind a matter of rounding: refuse it.
    for (const char* key : {"min", "max"}) {
      const auto& v = std::string(key) == "min" ? spec.pd_min : spec.pd_max;
      for (std::size_t k = 0; k < v.size(); ++k) {
        const double t = v[k] / spec.dx, off = std::fabs(t - std::nearbyint(t));
        if (std::isfinite(t) && off > 1e-9 + 8.0 * 2.220446049250313e-16 * std::fabs(t) && off <= 1e-6)
          errors.push_back({std::string("/pd_region/") + key + "/" + std::to_string(k),
                            "lies " + format_number(off) + " dx from the node at " + format_number(std::nearbyint(t) * spec.dx) +
                                ": closer than 1e-6 dx but outside the 1e-9 dx tolerance, so that node's kind would depend on "
                                "rounding; put the bound on the node or at least 1e-6 dx away"});
      }
    }
    for (const char* key : {"min", "max"}) {
      const auto& v = std::string(key) == "min" ? spec.pd_min : spec.pd_max;
      if (static_cast<int>(v.size()) != scene.dim)
        errors.push_back({std::string("/pd_region/") + key, "must have " + std::to_string(scene.dim) + " entries for scene " + spec.scene});
    }
  }

  if (d.contains("displacement")) {
    const json& disp = d["displacement"];
    for (const auto& e : disp["u"]) spec.displacement.u.push_back(e.get<std::string>());
    if (disp.contains("params"))
      for (const auto& [k, v] : disp["params"].items()) spec.displacement.params[k] = v.get<double>();
    if (static_cast<int>(spec.displacement.u.size()) != scene.dim) {
      errors.push_back({"/displacement/u", "needs one expression per component: " + std::to_string(scene.dim) + " for scene " + spec.scene});
    } else {
      ExpressionCheckMemo own;  // no caller's memo: this spec's one compile
      const auto found = (memo != nullptr ? *memo : own).errors(spec.displacement.u, spec.displacement.params);
      errors.insert(errors.end(), found.begin(), found.end());
    }
  }
}

// 3 and 3.0 are the same number: integral values are stored as integers, all others as doubles,
// so that equal specs hash equal and "integer" keys of the schema still accept the resolved spec.
void normalise_numbers(json& d) {
  if (d.is_number_float()) {
    const double v = d.get<double>();
    if (std::isfinite(v) && v == std::trunc(v) && std::fabs(v) < 9007199254740992.0) d = static_cast<std::int64_t>(v);
  } else if (d.is_object() || d.is_array()) {
    for (auto& v : d) normalise_numbers(v);
  }
}

// Fills in the defaults so that the stored spec says everything the run used.
void resolve_defaults(json& d, int dim) {
  if (!d.contains("pd_model")) d["pd_model"] = json::object();
  json& pdm = d["pd_model"];
  if (!pdm.contains("type")) pdm["type"] = "bond_based";
  if (!pdm.contains("alpha")) pdm["alpha"] = dim == 1 ? 1.0 : 3.0;
  if (dim == 2 && pdm["type"] == "bond_based" && !pdm.contains("gamma")) pdm["gamma"] = "auto";
  if (dim >= 2 && !d["material"].contains("thickness")) d["material"]["thickness"] = 1.0;
  if (d.contains("displacement") && !d["displacement"].contains("params")) d["displacement"]["params"] = json::object();
  normalise_numbers(d);  // last: the defaults above are numbers too
}

}  // namespace

std::vector<Error> ExpressionCheckMemo::errors(const std::vector<std::string>& u, const std::map<std::string, double>& params) {
  // The key holds every expression and every parameter's exact value (json writes doubles so that
  // they read back the same).
  const std::string key = json{{"u", u}, {"params", params}}.dump();
  {
    std::lock_guard lock(mutex_);
    if (auto it = seen_.find(key); it != seen_.end()) return it->second;
  }
  std::vector<Error> found;
  auto field = ExpressionField::compile(u, params);
  if (!field) found = field.errors();
  std::lock_guard lock(mutex_);
  return seen_.emplace(key, std::move(found)).first->second;
}

std::size_t ExpressionCheckMemo::compiled() const {
  std::lock_guard lock(mutex_);
  return seen_.size();
}

Outcome<Spec> parse_spec(const json& doc, const SceneRegistry& scenes, ExpressionCheckMemo* memo) {
  if (!doc.is_object()) return Error{"", "the spec must be a JSON object"};
  auto errors = schema_errors(doc);
  if (!errors.empty()) return errors;

  Spec spec;
  spec.scene = doc["scene"].get<std::string>();
  const Scene* scene = scenes.find(spec.scene);
  if (scene == nullptr) return Error{"/scene", "unknown scene '" + spec.scene + "'"};
  spec.doc = doc;
  resolve_defaults(spec.doc, scene->dim);
  check_common(spec, *scene, errors, memo);
  if (!errors.empty()) return errors;
  if (scene->check != nullptr) {
    auto more = scene->check(spec);
    if (!more.empty()) return more;
  }
  return spec;
}

namespace {

// SAX pass that only tracks where it is, so that a JSON error (a syntax error, or a number that
// overflows a double, e.g. 1e999) names the JSON Pointer of the value it broke in.
class LocatingSax final : public nlohmann::json_sax<json> {
 public:
  std::string pointer() const {
    std::string p;
    for (std::size_t k = 0; k < frames_.size(); ++k) {
      const Frame& f = frames_[k];
      if (f.object && !f.has_key) break;
      // The innermost array has not counted the element that failed yet.
      const long long index = k + 1 == frames_.size() ? f.index + 1 : f.index;
      p += "/" + (f.object ? escape_pointer_token(f.key) : std::to_string(index));
    }
    return p;
  }
  std::string message;

  bool null() override { return value(); }
  bool boolean(bool) override { return value(); }
  bool number_integer(number_integer_t) override { return value(); }
  bool number_unsigned(number_unsigned_t) override { return value(); }
  bool number_float(number_float_t, const string_t&) override { return value(); }
  bool string(string_t&) override { return value(); }
  bool binary(binary_t&) override { return value(); }
  bool start_object(std::size_t) override { return open(true); }
  bool key(string_t& k) override {
    frames_.back().key = k;
    frames_.back().has_key = true;
    return true;
  }
  bool end_object() override { return close(); }
  bool start_array(std::size_t) override { return open(false); }
  bool end_array() override { return close(); }
  bool parse_error(std::size_t, const std::string&, const nlohmann::detail::exception& e) override {
    message = e.what();
    return false;
  }

 private:
  struct Frame {
    bool object = false;
    bool has_key = false;
    std::string key;
    long long index = -1;
  };
  std::vector<Frame> frames_;
  // An array element starts: advance the index of the enclosing array.
  void element() {
    if (!frames_.empty() && !frames_.back().object) ++frames_.back().index;
  }
  bool value() {
    element();
    if (!frames_.empty() && frames_.back().object) frames_.back().has_key = false;
    return true;
  }
  bool open(bool object) {
    element();
    frames_.push_back({object, false, {}, -1});
    return true;
  }
  bool close() {
    frames_.pop_back();
    if (!frames_.empty() && frames_.back().object) frames_.back().has_key = false;
    return true;
  }
};

constexpr std::size_t kMaxJsonDepth = 64;

// nlohmann parses iteratively, but copying, comparing, dumping and schema checks recurse once per
// level: a body of 100,000 nested arrays overflows the stack later on. One pass over the raw text
// (brackets outside strings) finds where a document opens its 65th level; returns the length of
// the text before the container at depth 64 there, or npos when the nesting stays within the limit.
std::size_t too_deep(const std::string& text) {
  std::size_t depth = 0, deepest_open = 0;
  bool in_string = false, escaped = false;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char ch = text[i];
    if (in_string) {
      if (escaped) escaped = false;
      else if (ch == '\\') escaped = true;
      else if (ch == '"') in_string = false;
    } else if (ch == '"') {
      in_string = true;
    } else if (ch == '[' || ch == '{') {
      if (++depth == kMaxJsonDepth) deepest_open = i;
      if (depth > kMaxJsonDepth) return deepest_open;
    } else if ((ch == ']' || ch == '}') && depth > 0) {
      --depth;
    }
  }
  return std::string::npos;
}

}  // namespace

Outcome<json> parse_json_text(const std::string& text) {
  if (const std::size_t prefix = too_deep(text); prefix != std::string::npos) {
    // The prefix ends where the container at depth 64 begins: locating the parse error at its end
    // names that container's pointer.
    LocatingSax sax;
    try {
      json::sax_parse(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(prefix), &sax);
    } catch (const json::exception&) {
    }
    return Error{sax.pointer(), "nested deeper than " + std::to_string(kMaxJsonDepth) + " levels of arrays and objects"};
  }
  json doc;
  try {
    doc = json::parse(text, nullptr, false);  // no exceptions: a discarded value on any error
  } catch (const json::exception&) {
    doc = json(json::value_t::discarded);
  }
  if (!doc.is_discarded()) return doc;
  LocatingSax sax;
  try {
    json::sax_parse(text, &sax);
  } catch (const json::exception& e) {
    if (sax.message.empty()) sax.message = e.what();
  }
  // nlohmann quotes the bytes it read last, which may be invalid UTF-8: keep the message ASCII so
  // that it can travel in a JSON document (problem+json, result stores) itself.
  std::string why;
  for (unsigned char ch : sax.message.empty() ? std::string("parse error") : sax.message) {
    if (ch >= 0x20 && ch < 0x7f) {
      why += static_cast<char>(ch);
    } else {
      char hex[8];
      std::snprintf(hex, sizeof hex, "\\x%02x", ch);
      why += hex;
    }
  }
  return Error{sax.pointer(), "not valid JSON: " + why};
}

Outcome<Spec> parse_spec_text(const std::string& text, const SceneRegistry& scenes) {
  auto doc = parse_json_text(text);
  if (!doc) return doc.errors();
  return parse_spec(*doc, scenes);
}

}  // namespace ccmpd
