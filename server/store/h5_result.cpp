#include "store/h5_result.hpp"

#include <fcntl.h>
#include <hdf5.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <map>

#include "core/atomic_file.hpp"
#include "io/hdf5_read.hpp"
#include "io/result_file.hpp"
#include "store/text_file.hpp"

namespace ccmpd::server {

using io::H5Id;
using io::link_names;
using io::read_string_attr;
using io::read_string_set;

namespace {

struct H5Failure : std::runtime_error {
  using std::runtime_error::runtime_error;
};

}  // namespace

std::string result_file_name(std::int64_t job_id, int attempt) {
  return "j" + std::to_string(job_id) + ".a" + std::to_string(attempt) + ".h5";
}

std::string xdmf_path_of(const std::string& h5_path) {
  const std::string ext = ".h5";
  if (h5_path.size() >= ext.size() && h5_path.compare(h5_path.size() - ext.size(), ext.size(), ext) == 0)
    return h5_path.substr(0, h5_path.size() - ext.size()) + ".xdmf";
  return h5_path + ".xdmf";
}

std::string retarget_xdmf(const std::string& text, const std::string& h5_name) {
  // A reference is the text of a DataItem: FILE:/dataset. FILE starts after '>' (or white space).
  std::string out;
  out.reserve(text.size());
  std::size_t pos = 0;
  const std::string marker = ".h5:/";
  while (true) {
    const std::size_t hit = text.find(marker, pos);
    if (hit == std::string::npos) break;
    std::size_t begin = hit;
    while (begin > pos && text[begin - 1] != '>' && !std::isspace(static_cast<unsigned char>(text[begin - 1])) && text[begin - 1] != '"')
      --begin;
    out.append(text, pos, begin - pos);
    out += h5_name;
    out += ":/";
    pos = hit + marker.size();
  }
  out.append(text, pos, std::string::npos);
  return out;
}

namespace {

/// fsync of a file or a directory (a rename is durable once its directory is synced).
bool sync_path(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool ok = ::fsync(fd) == 0;
  ::close(fd);
  return ok;
}

}  // namespace

Outcome<bool> move_file(const std::string& from, const std::string& to) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_regular_file(from, ec)) return Error{"", "cannot move " + from + ": it does not exist", ErrorKind::io};
  // Same filesystem (the scratch directory is inside the data directory): a durable rename.
  if (sync_path(from) && ::rename(from.c_str(), to.c_str()) == 0) {
    const std::string parent = fs::path(to).parent_path().string();
    sync_path(parent.empty() ? "." : parent);
    return true;
  }
  if (errno != EXDEV) return Error{"", "cannot move " + from + " to " + to + ": " + errno_text(errno), ErrorKind::io};
  const std::string tmp = temporary_name(to);
  fs::copy_file(from, tmp, fs::copy_options::overwrite_existing, ec);
  if (ec) {
    fs::remove(tmp, ec);
    return Error{"", "cannot copy " + from + " to " + tmp + ": " + ec.message(), ErrorKind::io};
  }
  if (auto committed = commit_file(tmp, to); !committed) return committed.errors();
  fs::remove(from, ec);
  return true;
}

Outcome<bool> move_result_file(const std::string& from, const std::string& to) {
  namespace fs = std::filesystem;
  std::error_code ec;
  // The sidecar first (rewritten to name the file's new name), then the file itself: a job's .h5
  // in place means its sidecar is too.
  const std::string xdmf_from = xdmf_path_of(from);
  const std::string xdmf_to = xdmf_path_of(to);
  const bool has_xdmf = fs::is_regular_file(xdmf_from, ec);
  if (has_xdmf) {
    auto text = read_file(xdmf_from);
    if (!text) return Error{"", "cannot read " + xdmf_from, ErrorKind::io};
    if (auto written = write_file_atomic(xdmf_to, retarget_xdmf(*text, fs::path(to).filename().string())); !written)
      return written.errors();
  }
  if (auto moved = move_file(from, to); !moved) {
    if (has_xdmf) fs::remove(xdmf_to, ec);
    return moved.errors();
  }
  if (has_xdmf) fs::remove(xdmf_from, ec);
  return true;
}

Outcome<std::string> Hdf5ResultWriter::adopt(const AdoptRequest& r) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_regular_file(r.source, ec))
    return Error{"", "the engine wrote no result file (" + r.source + " is missing)", ErrorKind::io};
  fs::create_directories(dir_, ec);
  if (ec) return Error{"", "cannot create " + dir_ + ": " + ec.message(), ErrorKind::io};
  io::AttemptAttributes attrs;
  attrs.job_id = r.job_id;
  attrs.attempt = r.attempt;
  attrs.wall_s = r.stats.wall_s;
  attrs.cpu_s = r.stats.cpu_s;
  attrs.max_rss_kb = r.stats.max_rss_kb;
  if (auto added = io::add_attempt_attributes(r.source, attrs); !added) return added.errors();
  const std::string to = dir_ + "/" + result_file_name(r.job_id, r.attempt);
  if (auto moved = move_result_file(r.source, to); !moved) return moved.errors();
  return to;
}

void Hdf5ResultWriter::discard(const std::string& path) {
  std::error_code ec;
  std::filesystem::remove(path, ec);
  std::filesystem::remove(xdmf_path_of(path), ec);
}

namespace {

json read_doubles(hid_t loc, const char* name) {
  if (H5Lexists(loc, name, H5P_DEFAULT) <= 0) return nullptr;
  H5Id set(H5Dopen2(loc, name, H5P_DEFAULT), H5Dclose);
  if (!set.ok()) return nullptr;
  H5Id space(H5Dget_space(set), H5Sclose);
  if (H5Sget_simple_extent_ndims(space) > 2) return nullptr;
  hsize_t dims[2] = {1, 1};
  const int rank = H5Sget_simple_extent_dims(space, dims, nullptr);
  if (rank < 0) return nullptr;
  const std::size_t total = rank == 0 ? 1 : rank == 2 ? dims[0] * dims[1] : dims[0];
  std::vector<double> v(total);
  if (total && H5Dread(set, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0) return nullptr;
  json shape = rank == 2 ? json::array({dims[0], dims[1]}) : rank == 1 ? json::array({dims[0]}) : json::array();
  return {{"shape", shape}, {"data", v}};
}

/// NaN where the attribute is absent or not a scalar number (the callers test isfinite).
double read_double_attr(hid_t loc, const char* name) {
  return io::read_number_attr(loc, name).value_or(std::numeric_limits<double>::quiet_NaN());
}

}  // namespace

Outcome<json> read_result_file(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  H5Id file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!file.ok()) return Error{"", "cannot open HDF5 file " + path, ErrorKind::io};
  json out;
  out["format"] = read_string_attr(file, "format");
  if (out["format"].get<std::string>().rfind("ccmpd-result/", 0) != 0)
    return Error{"", path + " is not a ccmpd result file (format attribute '" + out["format"].get<std::string>() + "')", ErrorKind::io};
  out["scene"] = read_string_attr(file, "scene");
  out["spec_sha256"] = read_string_attr(file, "spec_sha256");
  out["code_version"] = read_string_attr(file, "code_version");
  for (const char* key : {"job_id", "attempt", "dim"}) {
    const double v = read_double_attr(file, key);
    if (std::isfinite(v)) out[key] = static_cast<std::int64_t>(v);
  }
  out["spec"] = json::parse(read_string_set(file, "spec"), nullptr, false);
  out["result"] = json::parse(read_string_set(file, "result"), nullptr, false);
  if (H5Lexists(file, "summary", H5P_DEFAULT) > 0) {
    H5Id g(H5Gopen2(file, "summary", H5P_DEFAULT), H5Gclose);
    for (const char* key : {"e_r", "sum_F", "sum_abs_F", "F_analytical"}) out["summary"][key] = read_doubles(g, key);
    for (const char* key : {"nodes", "pd_nodes", "horizon", "m", "dx", "gamma", "wall_s", "cpu_s", "max_rss_kb"}) {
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
    out["history_datasets"] = link_names(g);
  }
  if (H5Lexists(file, "steps", H5P_DEFAULT) > 0) {  // "ccmpd-result/2": the snapshot steps
    H5Id g(H5Gopen2(file, "steps", H5P_DEFAULT), H5Gclose);
    json steps = json::array();
    for (const auto& name : link_names(g)) {
      H5Id step(H5Gopen2(g, name.c_str(), H5P_DEFAULT), H5Gclose);
      const double v = step.ok() ? read_double_attr(step, "step") : std::numeric_limits<double>::quiet_NaN();
      if (std::isfinite(v)) steps.push_back(static_cast<std::int64_t>(v));
      else if (!name.empty() && name.find_first_not_of("0123456789") == std::string::npos && name.size() < 12) steps.push_back(std::stoll(name));
    }
    out["steps"] = steps;
  }
  return out;
}

}  // namespace ccmpd::server
