#include "io/hdf5_output.hpp"

#include <hdf5.h>
#include <unistd.h>

#include <cstdio>
#include <map>
#include <sstream>

#include "core/atomic_file.hpp"

namespace ccmpd {

namespace {

std::string step_name(int step) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%06d", step);
  return buf;
}

// RAII for HDF5 ids.
struct Id {
  hid_t id;
  herr_t (*close)(hid_t);
  ~Id() { if (id >= 0) close(id); }
};

bool write_doubles(hid_t loc, const std::string& name, const double* data, hsize_t rows, hsize_t cols) {
  hsize_t dims[2] = {rows, cols};
  Id space{H5Screate_simple(cols > 1 ? 2 : 1, dims, nullptr), H5Sclose};
  Id set{H5Dcreate2(loc, name.c_str(), H5T_NATIVE_DOUBLE, space.id, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose};
  if (set.id < 0) return false;
  return rows * cols == 0 || H5Dwrite(set.id, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) >= 0;
}

bool write_longs(hid_t loc, const std::string& name, const long long* data, hsize_t rows, hsize_t cols) {
  hsize_t dims[2] = {rows, cols};
  Id space{H5Screate_simple(cols > 1 ? 2 : 1, dims, nullptr), H5Sclose};
  Id set{H5Dcreate2(loc, name.c_str(), H5T_NATIVE_LLONG, space.id, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose};
  if (set.id < 0) return false;
  return rows * cols == 0 || H5Dwrite(set.id, H5T_NATIVE_LLONG, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) >= 0;
}

bool write_string(hid_t loc, const std::string& name, const std::string& text) {
  Id type{H5Tcopy(H5T_C_S1), H5Tclose};
  H5Tset_size(type.id, text.empty() ? 1 : text.size());
  Id space{H5Screate(H5S_SCALAR), H5Sclose};
  Id set{H5Dcreate2(loc, name.c_str(), type.id, space.id, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose};
  if (set.id < 0) return false;
  return H5Dwrite(set.id, type.id, H5S_ALL, H5S_ALL, H5P_DEFAULT, text.empty() ? "" : text.c_str()) >= 0;
}

// History columns: numbers -> one value per step (booleans as 0/1, e.g. target_met); objects of
// numbers -> key_sub; arrays -> k columns.
std::map<std::string, std::vector<double>> history_columns(const nlohmann::json& history, std::map<std::string, int>& width) {
  std::map<std::string, std::vector<double>> cols;
  auto add = [&](const std::string& key, const nlohmann::json& v) {
    if (v.is_number() || v.is_boolean()) {
      cols[key].push_back(v.is_boolean() ? (v.get<bool>() ? 1.0 : 0.0) : v.get<double>());
      width[key] = 1;
    } else if (v.is_array() && !v.empty() && v[0].is_number()) {
      for (const auto& x : v) cols[key].push_back(x.get<double>());
      width[key] = static_cast<int>(v.size());
    }
  };
  for (const auto& h : history)
    for (const auto& [k, v] : h.items()) {
      if (v.is_object()) {
        for (const auto& [k2, v2] : v.items()) add(k + "_" + k2, v2);
      } else {
        add(k, v);
      }
    }
  return cols;
}

// The dimension of a result's mesh: coordinate values per node (2: quadrilaterals, 3: hexahedra).
int mesh_dim(const Result& result) {
  const std::size_t n = result.node_kind.size();
  return n > 0 && result.coordinates.size() == 3 * n ? 3 : 2;
}

}  // namespace

std::string run_xdmf(const Result& result, const std::string& h5) {
  const int dim = mesh_dim(result);
  const std::size_t per_cell = dim == 3 ? 8 : 4;
  const std::size_t n = result.node_kind.size(), ncell = result.cells.size() / per_cell;
  const char* topology = dim == 3 ? "Hexahedron" : "Quadrilateral";
  const char* geometry = dim == 3 ? "XYZ" : "XY";
  std::ostringstream x;
  x << "<?xml version=\"1.0\" ?>\n<Xdmf Version=\"3.0\">\n <Domain>\n"
    << "  <Grid Name=\"steps\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (const auto& s : result.snapshots) {
    const std::string g = "/steps/" + step_name(s.step);
    x << "   <Grid Name=\"step " << s.step << "\" GridType=\"Uniform\">\n"
      << "    <Time Value=\"" << s.step << "\"/>\n"
      << "    <Topology TopologyType=\"" << topology << "\" NumberOfElements=\"" << ncell << "\">\n"
      << "     <DataItem Format=\"HDF\" NumberType=\"Int\" Precision=\"8\" Dimensions=\"" << ncell << " " << per_cell << "\">" << h5 << ":/mesh/cells</DataItem>\n"
      << "    </Topology>\n"
      << "    <Geometry GeometryType=\"" << geometry << "\">\n"
      << "     <DataItem Format=\"HDF\" NumberType=\"Float\" Precision=\"8\" Dimensions=\"" << n << " " << dim << "\">" << h5 << ":/mesh/coordinates</DataItem>\n"
      << "    </Geometry>\n"
      << "    <Attribute Name=\"displacement\" AttributeType=\"Vector\" Center=\"Node\">\n"
      << "     <DataItem Format=\"HDF\" NumberType=\"Float\" Precision=\"8\" Dimensions=\"" << n << " 3\">" << h5 << ":" << g << "/displacement</DataItem>\n"
      << "    </Attribute>\n";
    for (const char* name : {"damage", "node_type", "D2"})
      x << "    <Attribute Name=\"" << name << "\" AttributeType=\"Scalar\" Center=\"Node\">\n"
        << "     <DataItem Format=\"HDF\" NumberType=\"Float\" Precision=\"8\" Dimensions=\"" << n << "\">" << h5 << ":" << g << "/" << name << "</DataItem>\n"
        << "    </Attribute>\n";
    x << "   </Grid>\n";
  }
  x << "  </Grid>\n </Domain>\n</Xdmf>\n";
  return x.str();
}

Outcome<std::vector<double>> read_hdf5_doubles(const std::string& file, const std::string& dataset, std::vector<std::size_t>* shape) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  Id f{H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  if (f.id < 0) return Error{"", "cannot open " + file, ErrorKind::io};
  Id set{H5Dopen2(f.id, dataset.c_str(), H5P_DEFAULT), H5Dclose};
  if (set.id < 0) return Error{"", "no dataset " + dataset + " in " + file, ErrorKind::io};
  Id space{H5Dget_space(set.id), H5Sclose};
  hsize_t dims[4] = {0, 0, 0, 0};
  const int rank = H5Sget_simple_extent_dims(space.id, dims, nullptr);
  if (rank < 0 || rank > 4) return Error{"", "bad dataset shape " + dataset, ErrorKind::io};
  std::size_t count = 1;
  if (shape != nullptr) shape->clear();
  for (int k = 0; k < rank; ++k) {
    count *= static_cast<std::size_t>(dims[k]);
    if (shape != nullptr) shape->push_back(static_cast<std::size_t>(dims[k]));
  }
  std::vector<double> out(count);
  if (count > 0 && H5Dread(set.id, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
    return Error{"", "cannot read " + dataset, ErrorKind::io};
  return out;
}

Outcome<bool> write_run_hdf5(const std::string& dir, const Result& result, const Spec& spec) {
  const std::string final_h5 = dir + "/run.h5", tmp_h5 = temporary_name(final_h5);
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  {
    Id file{H5Fcreate(tmp_h5.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose};
    if (file.id < 0) return Error{"", "cannot create " + tmp_h5, ErrorKind::io};
    bool ok = write_string(file.id, "spec", spec.doc.dump()) && write_string(file.id, "spec_sha256", spec_hash(spec)) &&
              write_string(file.id, "code_version", code_version());
    {
      Id hist{H5Gcreate2(file.id, "history", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose};
      std::map<std::string, int> width;
      for (const auto& [k, v] : history_columns(result.history, width)) {
        const auto w = static_cast<hsize_t>(width[k]);
        ok = ok && write_doubles(hist.id, k, v.data(), v.size() / w, w);
      }
    }
    {
      Id mesh{H5Gcreate2(file.id, "mesh", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose};
      const auto n = static_cast<hsize_t>(result.node_kind.size());
      const auto dim = static_cast<hsize_t>(mesh_dim(result)), per_cell = static_cast<hsize_t>(dim == 3 ? 8 : 4);
      ok = ok && write_doubles(mesh.id, "coordinates", result.coordinates.data(), n, dim);
      ok = ok && write_longs(mesh.id, "cells", result.cells.data(), result.cells.size() / per_cell, per_cell);
    }
    {
      Id steps{H5Gcreate2(file.id, "steps", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose};
      for (const auto& s : result.snapshots) {
        Id g{H5Gcreate2(steps.id, step_name(s.step).c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose};
        const std::size_t n = s.damage.size();
        const std::size_t comps = n > 0 && s.displacement.size() == 3 * n ? 3 : 2;  // 2D: padded with u_z = 0
        std::vector<double> u3(3 * n, 0.0), kind(n);
        for (std::size_t p = 0; p < n; ++p) {
          for (std::size_t c = 0; c < comps; ++c) u3[3 * p + c] = s.displacement[comps * p + c];
          kind[p] = s.node_kind[p];
        }
        ok = ok && write_doubles(g.id, "displacement", u3.data(), n, 3) && write_doubles(g.id, "damage", s.damage.data(), n, 1) &&
             write_doubles(g.id, "node_type", kind.data(), n, 1) && write_doubles(g.id, "D2", s.d2.data(), n, 1);
        const double load = s.load;
        ok = ok && write_doubles(g.id, "load", &load, 1, 1);
      }
    }
    if (!ok) {
      ::unlink(tmp_h5.c_str());
      return Error{"", "writing " + tmp_h5 + " failed", ErrorKind::io};
    }
  }
  if (auto committed = commit_file(tmp_h5, final_h5); !committed) return committed.errors();
  return write_file_atomic(dir + "/run.xdmf", run_xdmf(result, "run.h5"));
}

}  // namespace ccmpd
