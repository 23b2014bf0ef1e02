#include "store/h5_result.hpp"

#include <hdf5.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <map>

#include "core/atomic_file.hpp"
#include "store/text_file.hpp"

namespace ccmpd::server {

namespace {

/// Closes an HDF5 identifier on scope exit.
class H5Id {
 public:
  H5Id(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  ~H5Id() { if (id_ >= 0) close_(id_); }
  H5Id(const H5Id&) = delete;
  H5Id& operator=(const H5Id&) = delete;
  operator hid_t() const { return id_; }
  bool ok() const { return id_ >= 0; }

 private:
  hid_t id_;
  herr_t (*close_)(hid_t);
};

struct H5Failure : std::runtime_error {
  using std::runtime_error::runtime_error;
};

void check(herr_t rc, const std::string& what) {
  if (rc < 0) throw H5Failure("HDF5: cannot write " + what);
}

void write_string(hid_t loc, const std::string& name, const std::string& text) {
  H5Id type(H5Tcopy(H5T_C_S1), H5Tclose);
  check(H5Tset_size(type, std::max<std::size_t>(1, text.size())), name);
  check(H5Tset_strpad(type, H5T_STR_NULLPAD), name);
  H5Id space(H5Screate(H5S_SCALAR), H5Sclose);
  H5Id set(H5Dcreate2(loc, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
  if (!set.ok()) throw H5Failure("HDF5: cannot create " + name);
  const std::string padded = text.empty() ? std::string(1, '\0') : text;
  check(H5Dwrite(set, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, padded.data()), name);
}

void attr_string(hid_t loc, const std::string& name, const std::string& text) {
  H5Id type(H5Tcopy(H5T_C_S1), H5Tclose);
  check(H5Tset_size(type, std::max<std::size_t>(1, text.size())), name);
  H5Id space(H5Screate(H5S_SCALAR), H5Sclose);
  H5Id attr(H5Acreate2(loc, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (!attr.ok()) throw H5Failure("HDF5: cannot create attribute " + name);
  const std::string padded = text.empty() ? std::string(1, '\0') : text;
  check(H5Awrite(attr, type, padded.data()), name);
}

void attr_double(hid_t loc, const std::string& name, double v) {
  H5Id space(H5Screate(H5S_SCALAR), H5Sclose);
  H5Id attr(H5Acreate2(loc, name.c_str(), H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (!attr.ok()) throw H5Failure("HDF5: cannot create attribute " + name);
  check(H5Awrite(attr, H5T_NATIVE_DOUBLE, &v), name);
}

void attr_int(hid_t loc, const std::string& name, std::int64_t v) {
  H5Id space(H5Screate(H5S_SCALAR), H5Sclose);
  H5Id attr(H5Acreate2(loc, name.c_str(), H5T_STD_I64LE, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (!attr.ok()) throw H5Failure("HDF5: cannot create attribute " + name);
  check(H5Awrite(attr, H5T_NATIVE_INT64, &v), name);
}

void write_doubles(hid_t loc, const std::string& name, const std::vector<double>& v, std::size_t cols = 1) {
  if (v.empty() || cols == 0) return;
  hsize_t dims[2] = {v.size() / cols, cols};
  H5Id space(H5Screate_simple(cols == 1 ? 1 : 2, dims, nullptr), H5Sclose);
  H5Id set(H5Dcreate2(loc, name.c_str(), H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
  if (!set.ok()) throw H5Failure("HDF5: cannot create " + name);
  check(H5Dwrite(set, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()), name);
}

void write_ints(hid_t loc, const std::string& name, const std::vector<int>& v) {
  if (v.empty()) return;
  hsize_t dims[1] = {v.size()};
  H5Id space(H5Screate_simple(1, dims, nullptr), H5Sclose);
  H5Id set(H5Dcreate2(loc, name.c_str(), H5T_STD_I32LE, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
  if (!set.ok()) throw H5Failure("HDF5: cannot create " + name);
  check(H5Dwrite(set, H5T_NATIVE_INT, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()), name);
}

std::vector<double> numbers(const json& v) {
  std::vector<double> out;
  if (v.is_number()) out.push_back(v.get<double>());
  else if (v.is_array())
    for (const auto& x : v) out.push_back(x.is_number() ? x.get<double>() : std::numeric_limits<double>::quiet_NaN());
  return out;
}

void flatten(const json& v, const std::string& prefix, std::map<std::string, json>& out) {
  if (v.is_object()) {
    for (const auto& [k, x] : v.items()) flatten(x, prefix.empty() ? k : prefix + "." + k, out);
  } else {
    out[prefix] = v;
  }
}

/// One dataset per key whose values are numbers (or equal-length arrays of numbers) in the records.
void write_history(hid_t file, const json& history) {
  H5Id group(H5Gcreate2(file, "history", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
  if (!group.ok()) throw H5Failure("HDF5: cannot create /history");
  write_string(group, "json", history.dump());
  const std::size_t steps = history.size();
  std::vector<std::map<std::string, json>> flat(steps);
  std::map<std::string, std::size_t> width;  // key -> columns (0: not numeric)
  for (std::size_t s = 0; s < steps; ++s) {
    flatten(history[s], "", flat[s]);
    for (const auto& [k, v] : flat[s]) {
      std::size_t w = 0;
      if (v.is_number()) w = 1;
      else if (v.is_array() && !v.empty()) {
        bool all = true;
        for (const auto& x : v) all = all && x.is_number();
        w = all ? v.size() : 0;
      }
      auto it = width.find(k);
      if (it == width.end()) width[k] = w;
      else if (it->second != w) it->second = 0;
    }
  }
  for (const auto& [k, w] : width) {
    if (w == 0 || k.empty()) continue;
    std::vector<double> data(steps * w, std::numeric_limits<double>::quiet_NaN());
    for (std::size_t s = 0; s < steps; ++s) {
      auto it = flat[s].find(k);
      if (it == flat[s].end()) continue;
      auto vals = numbers(it->second);
      for (std::size_t c = 0; c < w && c < vals.size(); ++c) data[s * w + c] = vals[c];
    }
    std::string name = k;
    for (char& ch : name) if (ch == '/') ch = '_';
    write_doubles(group, name, data, w);
  }
}

}  // namespace

Outcome<std::string> Hdf5ResultWriter::write(const ResultFile& f) {
  std::error_code ec;
  std::filesystem::create_directories(dir_, ec);
  if (ec) return Error{"", "cannot create " + dir_ + ": " + ec.message(), ErrorKind::io};
  const std::string base = dir_ + "/j" + std::to_string(f.job_id) + ".a" + std::to_string(f.attempt) + ".h5";
  const std::string tmp = base + ".tmp";
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  errno = 0;  // HDF5 reports no errno: a full disk or an I/O error is read from it below
  try {
    H5Id file(H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose);
    if (!file.ok()) throw H5Failure("HDF5: cannot create " + tmp);
    attr_string(file, "format", "ccmpd-result/1");
    attr_int(file, "job_id", f.job_id);
    attr_int(file, "attempt", f.attempt);
    attr_string(file, "scene", f.spec.value("scene", ""));
    attr_string(file, "spec_sha256", f.spec_hash);
    attr_string(file, "code_version", f.code_version);
    write_string(file, "spec", f.spec.dump());
    write_string(file, "result", f.result.dump());
    {
      H5Id summary(H5Gcreate2(file, "summary", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
      if (!summary.ok()) throw H5Failure("HDF5: cannot create /summary");
      for (const char* key : {"e_r", "sum_F", "sum_abs_F", "F_analytical"})
        if (f.summary.contains(key)) write_doubles(summary, key, numbers(f.summary[key]));
      for (const char* key : {"nodes", "pd_nodes", "horizon", "m", "dx", "gamma"})
        if (f.summary.contains(key) && f.summary[key].is_number()) attr_double(summary, key, f.summary[key].get<double>());
      attr_double(summary, "wall_s", f.stats.wall_s);
      attr_double(summary, "cpu_s", f.stats.cpu_s);
      attr_int(summary, "max_rss_kb", f.stats.max_rss_kb);
    }
    if (!f.kind.empty()) {
      H5Id nodes(H5Gcreate2(file, "nodes", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
      if (!nodes.ok()) throw H5Failure("HDF5: cannot create /nodes");
      const auto d = static_cast<std::size_t>(std::max(1, f.dim));
      write_doubles(nodes, "coordinates", f.coordinates, d);
      write_doubles(nodes, "reactions", f.reactions, d);
      write_ints(nodes, "kind", f.kind);
      if (f.out_of_balance.size() == f.reactions.size()) write_doubles(nodes, "out_of_balance", f.out_of_balance, d);
    }
    if (f.history.is_array() && !f.history.empty()) write_history(file, f.history);
    check(H5Fflush(file, H5F_SCOPE_GLOBAL), "flush");
  } catch (const std::exception& e) {
    const int err = errno;
    std::remove(tmp.c_str());
    std::string why = e.what();
    if (err == ENOSPC || err == EIO || err == EDQUOT) why += ": " + errno_text(err);
    return Error{"", why, ErrorKind::io};
  }
  if (auto committed = commit_file(tmp, base); !committed) return committed.errors();
  return base;
}

void Hdf5ResultWriter::discard(const std::string& path) { std::remove(path.c_str()); }

namespace {

std::string read_string_attr(hid_t loc, const char* name) {
  H5Id attr(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
  if (!attr.ok()) return {};
  H5Id type(H5Aget_type(attr), H5Tclose);
  const std::size_t n = H5Tget_size(type);
  std::string s(n, '\0');
  H5Id mem(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(mem, n);
  if (H5Aread(attr, mem, s.data()) < 0) return {};
  while (!s.empty() && s.back() == '\0') s.pop_back();
  return s;
}

std::string read_string_set(hid_t loc, const char* name) {
  H5Id set(H5Dopen2(loc, name, H5P_DEFAULT), H5Dclose);
  if (!set.ok()) return {};
  H5Id type(H5Dget_type(set), H5Tclose);
  const std::size_t n = H5Tget_size(type);
  std::string s(n, '\0');
  H5Id mem(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(mem, n);
  H5Tset_strpad(mem, H5T_STR_NULLPAD);
  if (H5Dread(set, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, s.data()) < 0) return {};
  while (!s.empty() && s.back() == '\0') s.pop_back();
  return s;
}

json read_doubles(hid_t loc, const char* name) {
  if (H5Lexists(loc, name, H5P_DEFAULT) <= 0) return nullptr;
  H5Id set(H5Dopen2(loc, name, H5P_DEFAULT), H5Dclose);
  H5Id space(H5Dget_space(set), H5Sclose);
  hsize_t dims[2] = {0, 1};
  const int rank = H5Sget_simple_extent_dims(space, dims, nullptr);
  const std::size_t total = rank == 2 ? dims[0] * dims[1] : dims[0];
  std::vector<double> v(total);
  if (total && H5Dread(set, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0) return nullptr;
  json out = {{"shape", rank == 2 ? json::array({dims[0], dims[1]}) : json::array({dims[0]})}, {"data", v}};
  return out;
}

double read_double_attr(hid_t loc, const char* name) {
  if (H5Aexists(loc, name) <= 0) return std::numeric_limits<double>::quiet_NaN();
  H5Id attr(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
  double v = 0;
  H5Aread(attr, H5T_NATIVE_DOUBLE, &v);
  return v;
}

}  // namespace

Outcome<json> read_result_file(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  H5Id file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!file.ok()) return Error{"", "cannot open HDF5 file " + path, ErrorKind::io};
  json out;
  out["format"] = read_string_attr(file, "format");
  out["scene"] = read_string_attr(file, "scene");
  out["spec_sha256"] = read_string_attr(file, "spec_sha256");
  out["code_version"] = read_string_attr(file, "code_version");
  const auto spec_text = read_string_set(file, "spec");
  const auto result_text = read_string_set(file, "result");
  out["spec"] = json::parse(spec_text, nullptr, false);
  out["result"] = json::parse(result_text, nullptr, false);
  if (H5Lexists(file, "summary", H5P_DEFAULT) > 0) {
    H5Id g(H5Gopen2(file, "summary", H5P_DEFAULT), H5Gclose);
    for (const char* key : {"e_r", "sum_F", "sum_abs_F", "F_analytical"}) out["summary"][key] = read_doubles(g, key);
    for (const char* key : {"nodes", "pd_nodes", "horizon", "m", "dx", "wall_s", "cpu_s"}) {
      const double v = read_double_attr(g, key);
      if (std::isfinite(v)) out["summary"][key] = v;
    }
  }
  if (H5Lexists(file, "nodes", H5P_DEFAULT) > 0) {
    H5Id g(H5Gopen2(file, "nodes", H5P_DEFAULT), H5Gclose);
    out["nodes"]["coordinates"] = read_doubles(g, "coordinates");
    out["nodes"]["reactions"] = read_doubles(g, "reactions");
    out["nodes"]["out_of_balance"] = read_doubles(g, "out_of_balance");  // null when absent
  }
  if (H5Lexists(file, "history", H5P_DEFAULT) > 0) {
    H5Id g(H5Gopen2(file, "history", H5P_DEFAULT), H5Gclose);
    out["history"] = json::parse(read_string_set(g, "json"), nullptr, false);
    H5G_info_t info{};
    H5Gget_info(g, &info);
    json names = json::array();
    for (hsize_t i = 0; i < info.nlinks; ++i) {
      char name[512];
      if (H5Lget_name_by_idx(g, ".", H5_INDEX_NAME, H5_ITER_INC, i, name, sizeof name, H5P_DEFAULT) > 0)
        names.push_back(std::string(name));
    }
    out["history_datasets"] = names;
  }
  return out;
}

}  // namespace ccmpd::server
