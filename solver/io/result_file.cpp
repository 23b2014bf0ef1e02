#include "io/result_file.hpp"
#include "io/hdf5_read.hpp"

#include <hdf5.h>
#include <zlib.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <map>
#include <stdexcept>

#include "core/atomic_file.hpp"
#include "io/csv_text.hpp"

namespace ccmpd::io {

namespace {

using nlohmann::json;

// Compression (WriteOptions; measured in docs/benchmarks.md, "result.h5"): the snapshot fields and
// the /nodes arrays are chunked (65,536 rows), byte-shuffled and deflated at level 1. On table 9's
// largest case that stores 77 MB of node arrays in 1.2 MB for ~0.1 s more than a contiguous write
// (level 4: 0.96 MB for 3x the time); the chunks are deflated on all threads.
constexpr hsize_t chunk_rows = 1 << 16;

struct H5Failure : std::runtime_error {
  using std::runtime_error::runtime_error;
};

void check(herr_t rc, const std::string& what) {
  if (rc < 0) throw H5Failure("HDF5: cannot write " + what);
}

hid_t group(hid_t loc, const char* name) {
  const hid_t g = H5Gcreate2(loc, name, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  if (g < 0) throw H5Failure(std::string("HDF5: cannot create group ") + name);
  return g;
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

// Attributes are replaced when they exist (add_attempt_attributes may run twice on one file).
hid_t fresh_attribute(hid_t loc, const std::string& name, hid_t type, hid_t space) {
  if (H5Aexists(loc, name.c_str()) > 0) check(H5Adelete(loc, name.c_str()), "attribute " + name);
  const hid_t a = H5Acreate2(loc, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
  if (a < 0) throw H5Failure("HDF5: cannot create attribute " + name);
  return a;
}

void attr_string(hid_t loc, const std::string& name, const std::string& text) {
  H5Id type(H5Tcopy(H5T_C_S1), H5Tclose);
  check(H5Tset_size(type, std::max<std::size_t>(1, text.size())), name);
  H5Id space(H5Screate(H5S_SCALAR), H5Sclose);
  H5Id attr(fresh_attribute(loc, name, type, space), H5Aclose);
  const std::string padded = text.empty() ? std::string(1, '\0') : text;
  check(H5Awrite(attr, type, padded.data()), name);
}

void attr_double(hid_t loc, const std::string& name, double v) {
  H5Id space(H5Screate(H5S_SCALAR), H5Sclose);
  H5Id attr(fresh_attribute(loc, name, H5T_IEEE_F64LE, space), H5Aclose);
  check(H5Awrite(attr, H5T_NATIVE_DOUBLE, &v), name);
}

void attr_int(hid_t loc, const std::string& name, std::int64_t v) {
  H5Id space(H5Screate(H5S_SCALAR), H5Sclose);
  H5Id attr(fresh_attribute(loc, name, H5T_STD_I64LE, space), H5Aclose);
  check(H5Awrite(attr, H5T_NATIVE_INT64, &v), name);
}

/// One chunk as HDF5's shuffle + deflate filters store it: the chunk's bytes transposed by byte
/// position (H5Z shuffle: byte j of element i goes to j * count + i), then zlib's compress2 (H5Z
/// deflate). `raw` is a whole chunk (the last one padded with zeros); `shuffled` and `scratch` are
/// the calling thread's buffers, reused from chunk to chunk (fresh pages are slow to touch).
bool shuffle_deflate(const unsigned char* raw, std::size_t bytes, std::size_t elem, int level, std::vector<unsigned char>& shuffled,
                     std::vector<unsigned char>& scratch, std::vector<unsigned char>& out) {
  const std::size_t count = bytes / elem;
  shuffled.resize(bytes);
  for (std::size_t i = 0; i < count; ++i)
    for (std::size_t j = 0; j < elem; ++j) shuffled[j * count + i] = raw[i * elem + j];
  uLongf len = compressBound(static_cast<uLong>(bytes));
  scratch.resize(len);
  if (compress2(scratch.data(), &len, shuffled.data(), static_cast<uLong>(bytes), level) != Z_OK) return false;
  out.assign(scratch.begin(), scratch.begin() + static_cast<std::ptrdiff_t>(len));
  return true;
}

/// rows x cols values of `elem` bytes (rank 1 when cols == 1); deflate > 0: chunked, shuffled and
/// deflated. HDF5 1.10 runs its filters on one thread, so the chunks are shuffled and deflated here
/// on all threads (OpenMP) and stored with H5Dwrite_chunk; the file is the same as through the
/// filter pipeline (h5py, h5dump and ParaView read it with the standard filters).
void write_array(hid_t loc, const std::string& name, const void* data, hsize_t rows, hsize_t cols, std::size_t elem, hid_t file_type,
                 hid_t mem_type, int deflate) {
  hsize_t dims[2] = {rows, cols};
  const int rank = cols == 1 ? 1 : 2;
  H5Id space(H5Screate_simple(rank, dims, nullptr), H5Sclose);
  H5Id dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
  const bool deflated = deflate > 0 && rows > 0;
  const hsize_t crows = std::min(rows, chunk_rows);
  if (deflated) {
    hsize_t chunk[2] = {crows, cols};
    check(H5Pset_chunk(dcpl, rank, chunk), name + " (chunks)");
    check(H5Pset_shuffle(dcpl), name + " (shuffle)");
    check(H5Pset_deflate(dcpl, static_cast<unsigned>(deflate)), name + " (deflate)");
  }
  H5Id set(H5Dcreate2(loc, name.c_str(), file_type, space, H5P_DEFAULT, dcpl, H5P_DEFAULT), H5Dclose);
  if (!set.ok()) throw H5Failure("HDF5: cannot create " + name);
  if (rows * cols == 0) return;
  if (!deflated) {
    check(H5Dwrite(set, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), name);
    return;
  }
  // The stored chunks are little-endian (the file types are *LE); so is this machine's memory.
  static_assert(std::endian::native == std::endian::little, "chunks are written in the memory byte order");
  const std::size_t chunks = static_cast<std::size_t>((rows + crows - 1) / crows);
  const std::size_t row_bytes = static_cast<std::size_t>(cols) * elem, chunk_bytes = static_cast<std::size_t>(crows) * row_bytes;
  const auto* bytes = static_cast<const unsigned char*>(data);
  std::vector<std::vector<unsigned char>> packed(chunks);
  std::vector<char> ok(chunks, 0);
#pragma omp parallel
  {
    std::vector<unsigned char> padded, shuffled, scratch;
#pragma omp for schedule(dynamic, 1)
    for (long long c = 0; c < static_cast<long long>(chunks); ++c) {
      const auto k = static_cast<std::size_t>(c);
      const std::size_t first = k * static_cast<std::size_t>(crows);
      const std::size_t n = std::min(static_cast<std::size_t>(crows), static_cast<std::size_t>(rows) - first);
      const unsigned char* raw = bytes + first * row_bytes;
      if (n < crows) {  // the last chunk: HDF5 stores whole chunks
        padded.assign(chunk_bytes, 0);
        std::memcpy(padded.data(), raw, n * row_bytes);
        raw = padded.data();
      }
      ok[k] = shuffle_deflate(raw, chunk_bytes, elem, deflate, shuffled, scratch, packed[k]) ? 1 : 0;
    }
  }
  for (std::size_t c = 0; c < chunks; ++c) {
    if (!ok[c]) throw H5Failure("zlib: cannot deflate " + name);
    hsize_t offset[2] = {static_cast<hsize_t>(c) * crows, 0};
    check(H5Dwrite_chunk(set, H5P_DEFAULT, 0, offset, packed[c].size(), packed[c].data()), name);
  }
}

void write_doubles(hid_t loc, const std::string& name, const std::vector<double>& v, std::size_t cols, int deflate = 0) {
  write_array(loc, name, v.data(), v.size() / cols, cols, sizeof(double), H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, deflate);
}

void write_ints(hid_t loc, const std::string& name, const std::vector<int>& v, int deflate = 0) {
  write_array(loc, name, v.data(), v.size(), 1, sizeof(int), H5T_STD_I32LE, H5T_NATIVE_INT, deflate);
}

std::vector<double> numbers(const json& v) {
  std::vector<double> out;
  if (v.is_number()) out.push_back(v.get<double>());
  else if (v.is_boolean()) out.push_back(v.get<bool>() ? 1.0 : 0.0);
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

/// The history as the service's file has it (server/store/h5_result.cpp, "ccmpd-result/1"): the
/// records as JSON, and one float64 dataset per key whose values are numbers, booleans (0/1, e.g.
/// target_met) or equal-length arrays of numbers; nested keys joined by '.'; NaN where a step lacks it.
void write_history(hid_t file, const json& history) {
  H5Id g(group(file, "history"), H5Gclose);
  write_string(g, "json", history.dump());
  const std::size_t steps = history.size();
  std::vector<std::map<std::string, json>> flat(steps);
  std::map<std::string, std::size_t> width;  // key -> columns (0: not numeric)
  for (std::size_t s = 0; s < steps; ++s) {
    flatten(history[s], "", flat[s]);
    for (const auto& [k, v] : flat[s]) {
      std::size_t w = 0;
      if (v.is_number() || v.is_boolean()) w = 1;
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
    if (w == 0 || k.empty() || k == "json") continue;
    std::vector<double> data(steps * w, std::numeric_limits<double>::quiet_NaN());
    for (std::size_t s = 0; s < steps; ++s) {
      auto it = flat[s].find(k);
      if (it == flat[s].end()) continue;
      auto vals = numbers(it->second);
      for (std::size_t c = 0; c < w && c < vals.size(); ++c) data[s * w + c] = vals[c];
    }
    std::string name = k;
    for (char& ch : name) if (ch == '/') ch = '_';
    write_doubles(g, name, data, w);
  }
}

std::string step_name(int step) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%06d", step);
  return buf;
}

/// Coordinate values per node: from the result's arrays (a 3D scene's spec may say so too, but a
/// hand-built result in a test need not match its spec), else the spec's.
int result_dim(const Result& r, const Spec& spec) {
  const std::size_t n = r.node_kind.size();
  if (n > 0 && r.coordinates.size() % n == 0 && r.coordinates.size() / n >= 1 && r.coordinates.size() / n <= 3)
    return static_cast<int>(r.coordinates.size() / n);
  return std::clamp(spec.dim, 1, 3);
}

std::string xdmf_path(const std::string& h5_path) {
  std::filesystem::path p(h5_path);
  p.replace_extension(".xdmf");
  return p.string();
}

void write_file(hid_t file, const Result& result, const Spec& spec, const WriteOptions& opt) {
  const int dim = result_dim(result, spec);
  const auto d = static_cast<std::size_t>(dim);
  const std::size_t n = result.node_kind.size();
  attr_string(file, "format", result_format);
  attr_string(file, "scene", result.scene.empty() ? spec.scene : result.scene);
  attr_int(file, "dim", dim);
  attr_string(file, "spec_sha256", spec_hash(spec));
  attr_string(file, "code_version", code_version());
  write_string(file, "spec", spec.doc.dump());
  write_string(file, "result", to_json(result, spec).dump());
  {
    H5Id s(group(file, "summary"), H5Gclose);
    auto vec = [&](const char* key, const std::vector<double>& v) {
      if (!v.empty()) write_doubles(s, key, v, 1);
    };
    vec("e_r", result.e_r);
    vec("sum_F", result.sum_F);
    vec("sum_abs_F", result.sum_abs_F);
    if (result.F_analytical) vec("F_analytical", *result.F_analytical);
    attr_double(s, "nodes", static_cast<double>(result.nodes));
    attr_double(s, "pd_nodes", static_cast<double>(result.pd_nodes));
    attr_double(s, "horizon", result.horizon);
    attr_double(s, "m", result.m);
    attr_double(s, "dx", result.dx);
    if (result.gamma) attr_double(s, "gamma", *result.gamma);
  }
  if (n > 0) {
    H5Id g(group(file, "nodes"), H5Gclose);
    const int z = opt.node_deflate;
    if (result.coordinates.size() == n * d) write_doubles(g, "coordinates", result.coordinates, d, z);
    if (result.reactions.size() == n * d) write_doubles(g, "reactions", result.reactions, d, z);
    write_ints(g, "kind", result.node_kind, z);
    if (result.node_out_of_balance.size() == n * d) write_doubles(g, "out_of_balance", result.node_out_of_balance, d, z);
  }
  if (result.history.is_array() && !result.history.empty()) write_history(file, result.history);
  const std::size_t per_cell = dim == 3 ? 8 : 4;
  const bool cells = !result.cells.empty() && result.cells.size() % per_cell == 0;
  if (n > 0) {
    H5Id g(group(file, "mesh"), H5Gclose);
    if (cells) {
      write_array(g, "cells", result.cells.data(), result.cells.size() / per_cell, per_cell, sizeof(long long), H5T_STD_I64LE, H5T_NATIVE_LLONG, 0);
    } else {
      // Scenes without cells: one vertex per node, the XDMF Polyvertex connectivity (readers such
      // as meshio want it spelled out; 0, 1, ..., n-1 deflates to almost nothing).
      std::vector<int> vertices(n);
      for (std::size_t i = 0; i < n; ++i) vertices[i] = static_cast<int>(i);
      write_ints(g, "vertices", vertices, std::max(1, opt.node_deflate));
    }
    // XDMF has no one-coordinate geometry: 1D points are X_Y_Z with Y = Z = these zeros.
    if (dim == 1) write_doubles(g, "zeros", std::vector<double>(n, 0.0), 1);
  }
  if (!result.snapshots.empty()) {
    H5Id steps(group(file, "steps"), H5Gclose);
    for (const auto& snap : result.snapshots) {
      H5Id g(group(steps, step_name(snap.step).c_str()), H5Gclose);
      attr_int(g, "step", snap.step);
      attr_double(g, "load", snap.load);
      const std::size_t m = snap.damage.size();
      const std::size_t comps = m > 0 ? snap.displacement.size() / m : 0;
      std::vector<double> u3(3 * m, 0.0);  // 2D: padded with u_z = 0, so that ParaView sees a vector
      for (std::size_t p = 0; p < m; ++p)
        for (std::size_t c = 0; c < comps && c < 3; ++c) u3[3 * p + c] = snap.displacement[comps * p + c];
      write_doubles(g, "displacement", u3, 3, opt.snapshot_deflate);
      write_doubles(g, "damage", snap.damage, 1, opt.snapshot_deflate);
      write_ints(g, "node_type", snap.node_kind, opt.snapshot_deflate);
      if (!snap.node_kind_scheme2.empty()) write_ints(g, "node_type_scheme2", snap.node_kind_scheme2, opt.snapshot_deflate);
      if (!snap.d2.empty()) write_doubles(g, "D2", snap.d2, 1, opt.snapshot_deflate);
    }
  }
}

Error io_error(const std::string& why) { return Error{"", why, ErrorKind::io}; }

/// A file error with errno's text when the system gave one (a full disk: "No space left on device").
Error write_error(const std::string& what, int err) {
  std::string why = what;
  if (err == ENOSPC || err == EIO || err == EDQUOT || err == EACCES || err == EROFS) why += ": " + std::string(std::strerror(err));
  return io_error(why);
}

// --- reading ---

bool exists(hid_t loc, const std::string& name) { return H5Lexists(loc, name.c_str(), H5P_DEFAULT) > 0; }

/// The first dimension of a dataset (0 where it is missing).
std::size_t rows_of(hid_t loc, const char* name) {
  if (!exists(loc, name)) return 0;
  H5Id set(H5Dopen2(loc, name, H5P_DEFAULT), H5Dclose);
  H5Id space(H5Dget_space(set), H5Sclose);
  hsize_t dims[4] = {0, 0, 0, 0};
  if (H5Sget_simple_extent_ndims(space) < 1 || H5Sget_simple_extent_ndims(space) > 4) return 0;
  H5Sget_simple_extent_dims(space, dims, nullptr);
  return static_cast<std::size_t>(dims[0]);
}

Outcome<std::vector<double>> read_doubles_in(hid_t file, const std::string& file_name, const std::string& dataset,
                                             std::vector<std::size_t>* shape) {
  if (!exists(file, dataset)) return Error{"", "no dataset " + dataset + " in " + file_name, ErrorKind::invalid_spec};
  H5Id set(H5Dopen2(file, dataset.c_str(), H5P_DEFAULT), H5Dclose);
  if (!set.ok()) return io_error("cannot open " + dataset + " in " + file_name);
  H5Id space(H5Dget_space(set), H5Sclose);
  hsize_t dims[4] = {0, 0, 0, 0};
  const int rank = H5Sget_simple_extent_ndims(space);
  if (rank < 0 || rank > 4) return io_error("bad dataset shape " + dataset + " in " + file_name);
  H5Sget_simple_extent_dims(space, dims, nullptr);
  std::size_t count = 1;
  if (shape != nullptr) shape->clear();
  for (int k = 0; k < rank; ++k) {
    count *= static_cast<std::size_t>(dims[k]);
    if (shape != nullptr) shape->push_back(static_cast<std::size_t>(dims[k]));
  }
  std::vector<double> out(count);
  if (count > 0 && H5Dread(set, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
    return io_error("cannot read " + dataset + " in " + file_name);
  return out;
}

/// Opens a file read-only, errors as values.
Outcome<hid_t> open_read(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return io_error("cannot read " + path + ": no such file");
  if (H5Fis_hdf5(path.c_str()) <= 0) return io_error("cannot read " + path + ": not an HDF5 file");
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return io_error("cannot open HDF5 file " + path);
  return f;
}

/// A field or step name may not walk the file's groups.
bool plain_name(const std::string& s) { return !s.empty() && s != "." && s != ".." && s.find('/') == std::string::npos; }

std::string xdmf_item(const std::string& dims, const char* number_type, int precision, const std::string& h5, const std::string& dataset) {
  return "<DataItem Format=\"HDF\" NumberType=\"" + std::string(number_type) + "\" Precision=\"" + std::to_string(precision) +
         "\" Dimensions=\"" + dims + "\">" + h5 + ":" + dataset + "</DataItem>";
}

}  // namespace

std::string result_xdmf(const Result& result, const Spec& spec, const std::string& h5) {
  const int dim = result_dim(result, spec);
  const std::size_t n = result.node_kind.size(), per_cell = dim == 3 ? 8 : 4;
  const bool cells = !result.cells.empty() && result.cells.size() % per_cell == 0;
  const std::size_t ncell = cells ? result.cells.size() / per_cell : 0;
  const std::string N = std::to_string(n), D = std::to_string(dim);
  std::string x = "<?xml version=\"1.0\" ?>\n<Xdmf Version=\"3.0\">\n <Domain>\n";
  // The mesh of every grid: cells where the scene has them, else one vertex per node.
  std::string mesh;
  if (cells) {
    mesh += "    <Topology TopologyType=\"" + std::string(dim == 3 ? "Hexahedron" : "Quadrilateral") + "\" NumberOfElements=\"" +
            std::to_string(ncell) + "\">\n     " + xdmf_item(std::to_string(ncell) + " " + std::to_string(per_cell), "Int", 8, h5, "/mesh/cells") +
            "\n    </Topology>\n";
  } else {
    mesh += "    <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" + N + "\" NodesPerElement=\"1\">\n     " +
            xdmf_item(N + " 1", "Int", 4, h5, "/mesh/vertices") + "\n    </Topology>\n";
  }
  if (dim == 1) {
    mesh += "    <Geometry GeometryType=\"X_Y_Z\">\n     " + xdmf_item(N, "Float", 8, h5, "/nodes/coordinates") + "\n     " +
            xdmf_item(N, "Float", 8, h5, "/mesh/zeros") + "\n     " + xdmf_item(N, "Float", 8, h5, "/mesh/zeros") + "\n    </Geometry>\n";
  } else {
    mesh += "    <Geometry GeometryType=\"" + std::string(dim == 3 ? "XYZ" : "XY") + "\">\n     " +
            xdmf_item(N + " " + D, "Float", 8, h5, "/nodes/coordinates") + "\n    </Geometry>\n";
  }
  auto attribute = [&](const std::string& name, const std::string& type, const std::string& dims, const char* number, int precision,
                       const std::string& dataset) {
    return "    <Attribute Name=\"" + name + "\" AttributeType=\"" + type + "\" Center=\"Node\">\n     " +
           xdmf_item(dims, number, precision, h5, dataset) + "\n    </Attribute>\n";
  };
  // n x dim node vectors: a Vector in 3D; 2 components are a Matrix (ParaView: a 2-component array).
  const std::string vec_type = dim == 3 ? "Vector" : dim == 2 ? "Matrix" : "Scalar";
  const std::string vec_dims = dim == 1 ? N : N + " " + D;
  if (result.snapshots.empty()) {
    x += "  <Grid Name=\"result\" GridType=\"Uniform\">\n" + mesh;
    x += attribute("kind", "Scalar", N, "Int", 4, "/nodes/kind");
    if (result.reactions.size() == n * static_cast<std::size_t>(dim)) x += attribute("reactions", vec_type, vec_dims, "Float", 8, "/nodes/reactions");
    if (!result.node_out_of_balance.empty() && result.node_out_of_balance.size() == n * static_cast<std::size_t>(dim))
      x += attribute("out_of_balance", vec_type, vec_dims, "Float", 8, "/nodes/out_of_balance");
    x += "  </Grid>\n";
  } else {
    x += "  <Grid Name=\"steps\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
    for (const auto& s : result.snapshots) {
      const std::string g = "/steps/" + step_name(s.step);
      x += "   <Grid Name=\"step " + std::to_string(s.step) + "\" GridType=\"Uniform\">\n";
      x += "    <Time Value=\"" + std::to_string(s.step) + "\"/>\n";
      x += mesh;
      x += attribute("displacement", "Vector", N + " 3", "Float", 8, g + "/displacement");
      x += attribute("damage", "Scalar", N, "Float", 8, g + "/damage");
      x += attribute("node_type", "Scalar", N, "Int", 4, g + "/node_type");
      if (!s.node_kind_scheme2.empty()) x += attribute("node_type_scheme2", "Scalar", N, "Int", 4, g + "/node_type_scheme2");
      if (!s.d2.empty()) x += attribute("D2", "Scalar", N, "Float", 8, g + "/D2");
      x += "   </Grid>\n";
    }
    x += "  </Grid>\n";
  }
  x += " </Domain>\n</Xdmf>\n";
  return x;
}

Outcome<bool> write_result_file(const std::string& path, const Result& result, const Spec& spec) {
  return write_result_file(path, result, spec, WriteOptions{});
}

Outcome<bool> write_result_file(const std::string& path, const Result& result, const Spec& spec, const WriteOptions& options) {
  const std::string tmp = temporary_name(path);
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  errno = 0;  // HDF5 reports no errno: a full disk or an I/O error is read from it below
  try {
    H5Id file(H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose);
    if (!file.ok()) {
      const int err = errno;
      return write_error("cannot create " + tmp, err);
    }
    write_file(file, result, spec, options);
    check(H5Fflush(file, H5F_SCOPE_GLOBAL), "flush");
  } catch (const std::exception& e) {
    const int err = errno;
    std::remove(tmp.c_str());
    return write_error(std::string(e.what()) + " (" + path + ")", err);
  }
  if (auto committed = commit_file(tmp, path); !committed) return committed.errors();
  return write_file_atomic(xdmf_path(path), result_xdmf(result, spec, std::filesystem::path(path).filename().string()));
}

Outcome<bool> add_attempt_attributes(const std::string& path, const AttemptAttributes& a) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  errno = 0;
  try {
    H5Id file(H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT), H5Fclose);
    if (!file.ok()) return io_error("cannot open " + path + " for writing");
    attr_int(file, "job_id", a.job_id);
    attr_int(file, "attempt", a.attempt);
    const hid_t s = exists(file, "summary") ? H5Gopen2(file, "summary", H5P_DEFAULT) : group(file, "summary");
    H5Id summary(s, H5Gclose);
    if (!summary.ok()) throw H5Failure("HDF5: cannot open /summary");
    attr_double(summary, "wall_s", a.wall_s);
    attr_double(summary, "cpu_s", a.cpu_s);
    attr_int(summary, "max_rss_kb", a.max_rss_kb);
    check(H5Fflush(file, H5F_SCOPE_GLOBAL), "flush");
  } catch (const std::exception& e) {
    return write_error(std::string(e.what()) + " (" + path + ")", errno);
  }
  return true;
}

Outcome<std::vector<double>> read_hdf5_doubles(const std::string& path, const std::string& dataset, std::vector<std::size_t>* shape) {
  auto f = open_read(path);
  if (!f) return f.errors();
  H5Id file(*f, H5Fclose);
  return read_doubles_in(file, path, dataset, shape);
}

Outcome<FieldIndex> read_field_index(const std::string& path) {
  auto f = open_read(path);
  if (!f) return f.errors();
  H5Id file(*f, H5Fclose);
  FieldIndex idx;
  idx.format = read_string_attr(file, "format");
  idx.scene = read_string_attr(file, "scene");
  idx.dim = static_cast<int>(read_number_attr(file, "dim").value_or(1.0));
  if (exists(file, "nodes")) {
    H5Id g(H5Gopen2(file, "nodes", H5P_DEFAULT), H5Gclose);
    idx.node_fields = link_names(g);
    idx.nodes = rows_of(g, "kind");
  }
  if (exists(file, "mesh/cells")) {
    H5Id g(H5Gopen2(file, "mesh", H5P_DEFAULT), H5Gclose);
    idx.cells = rows_of(g, "cells");
  }
  if (exists(file, "history")) {
    H5Id g(H5Gopen2(file, "history", H5P_DEFAULT), H5Gclose);
    for (auto& name : link_names(g))
      if (name != "json") idx.history_fields.push_back(std::move(name));
  }
  if (exists(file, "steps")) {
    H5Id steps(H5Gopen2(file, "steps", H5P_DEFAULT), H5Gclose);
    for (const auto& name : link_names(steps)) {  // zero-padded: name order is step order
      H5Id g(H5Gopen2(steps, name.c_str(), H5P_DEFAULT), H5Gclose);
      if (!g.ok()) return io_error("cannot open /steps/" + name + " in " + path);
      StepInfo s;
      s.step = static_cast<int>(read_number_attr(g, "step").value_or(std::atof(name.c_str())));
      s.load = read_number_attr(g, "load").value_or(std::numeric_limits<double>::quiet_NaN());
      s.fields = link_names(g);
      idx.steps.push_back(std::move(s));
    }
  }
  return idx;
}

Outcome<Field> read_field(const std::string& path, const std::string& name, std::optional<int> step) {
  auto f = open_read(path);
  if (!f) return f.errors();
  H5Id file(*f, H5Fclose);
  std::string dataset;
  if (step) {
    const std::string g = "/steps/" + step_name(*step);
    if (*step < 0 || !exists(file, "steps") || !exists(file, g)) return Error{"", "no step " + std::to_string(*step) + " in " + path, ErrorKind::invalid_spec};
    if (!plain_name(name) || !exists(file, g + "/" + name))
      return Error{"", "no field '" + name + "' at step " + std::to_string(*step) + " in " + path, ErrorKind::invalid_spec};
    dataset = g + "/" + name;
  } else if (name == "cells") {
    if (!exists(file, "mesh") || !exists(file, "mesh/cells")) return Error{"", "no field 'cells' in " + path + " (the scene has no cells)", ErrorKind::invalid_spec};
    dataset = "/mesh/cells";
  } else if (name.rfind("history/", 0) == 0) {
    const std::string key = name.substr(8);
    if (!plain_name(key) || key == "json" || !exists(file, "history") || !exists(file, "history/" + key))
      return Error{"", "no history field '" + key + "' in " + path, ErrorKind::invalid_spec};
    dataset = "/history/" + key;
  } else {
    if (!plain_name(name) || !exists(file, "nodes") || !exists(file, "nodes/" + name)) {
      std::string why = "no field '" + name + "' in " + path;
      for (const char* s : {"displacement", "damage", "node_type", "node_type_scheme2", "D2"})
        if (name == s) why += " without a step (a snapshot field: give step=K)";
      return Error{"", why, ErrorKind::invalid_spec};
    }
    dataset = "/nodes/" + name;
  }
  Field out;
  out.name = name;
  out.step = step;
  auto data = read_doubles_in(file, path, dataset, &out.shape);
  if (!data) return data.errors();
  out.data = std::move(*data);
  return out;
}

Outcome<nlohmann::json> read_result_document(const std::string& path) {
  auto f = open_read(path);
  if (!f) return f.errors();
  H5Id file(*f, H5Fclose);
  json out;
  for (const char* key : {"format", "scene", "spec_sha256", "code_version"}) out[key] = read_string_attr(file, key);
  for (const char* key : {"dim", "job_id", "attempt"})
    if (auto v = read_number_attr(file, key)) out[key] = static_cast<std::int64_t>(*v);
  out["spec"] = json::parse(read_string_set(file, "spec"), nullptr, false);
  out["result"] = json::parse(read_string_set(file, "result"), nullptr, false);
  if (out["spec"].is_discarded() || out["result"].is_discarded()) return io_error(path + ": /spec or /result is not JSON");
  if (exists(file, "summary")) {
    H5Id g(H5Gopen2(file, "summary", H5P_DEFAULT), H5Gclose);
    json s = json::object();
    for (const char* key : {"e_r", "sum_F", "sum_abs_F", "F_analytical"})
      if (exists(g, key)) {
        auto v = read_doubles_in(g, path, key, nullptr);
        if (!v) return v.errors();
        s[key] = *v;
      }
    for (const char* key : {"nodes", "pd_nodes", "horizon", "m", "dx", "gamma", "wall_s", "cpu_s", "max_rss_kb"})
      if (auto v = read_number_attr(g, key)) s[key] = *v;
    out["summary"] = s;
  }
  return out;
}

Outcome<std::vector<std::string>> export_csv(const std::string& path, const std::string& dir) {
  auto idx = read_field_index(path);
  if (!idx) return idx.errors();
  if (idx->format.rfind("ccmpd-result/", 0) != 0) return io_error(path + " is not a ccmpd result file (format '" + idx->format + "')");
  if (idx->nodes == 0) return Error{"", path + " has no node arrays (/nodes) to export", ErrorKind::invalid_spec};
  const int dim = std::clamp(idx->dim, 1, 3);
  auto coords = read_field(path, "coordinates");
  auto kind = read_field(path, "kind");
  auto reactions = read_field(path, "reactions");
  for (const auto* o : {&coords, &kind, &reactions})
    if (!*o) return o->errors();
  const std::size_t n = idx->nodes, d = static_cast<std::size_t>(dim);
  if (coords->data.size() != n * d || reactions->data.size() != n * d || kind->data.size() != n)
    return io_error(path + ": /nodes arrays disagree with " + std::to_string(n) + " nodes x " + std::to_string(dim));
  std::vector<int> k(n);
  for (std::size_t i = 0; i < n; ++i) k[i] = static_cast<int>(kind->data[i]);
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return io_error("cannot create directory " + dir + ": " + ec.message());
  std::vector<std::string> written;
  const std::string r = dir + "/reactions.csv";
  if (auto w = write_file_atomic(r, reactions_csv(coords->data, k, reactions->data, dim)); !w) return w.errors();
  written.push_back(r);
  if (std::find(idx->node_fields.begin(), idx->node_fields.end(), "out_of_balance") != idx->node_fields.end()) {
    auto b = read_field(path, "out_of_balance");
    if (!b) return b.errors();
    if (b->data.size() != n * d) return io_error(path + ": /nodes/out_of_balance is not " + std::to_string(n) + " x " + std::to_string(dim));
    const std::string o = dir + "/out_of_balance.csv";
    if (auto w = write_file_atomic(o, out_of_balance_csv(coords->data, k, b->data, dim)); !w) return w.errors();
    written.push_back(o);
  }
  return written;
}

}  // namespace ccmpd::io
