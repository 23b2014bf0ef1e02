#include "io/hdf5_read.hpp"

namespace ccmpd::io {

std::string read_string_attr(hid_t loc, const char* name) {
  if (H5Aexists(loc, name) <= 0) return {};
  H5Id attr(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
  if (!attr.ok()) return {};
  H5Id type(H5Aget_type(attr), H5Tclose);
  if (H5Tget_class(type) != H5T_STRING) return {};
  if (H5Tis_variable_str(type) > 0) {  // h5py's default, and what other writers may use
    H5Id mem(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(mem, H5T_VARIABLE);
    char* p = nullptr;
    if (H5Aread(attr, mem, &p) < 0 || p == nullptr) return {};
    std::string s(p);
    H5free_memory(p);
    return s;
  }
  const std::size_t n = H5Tget_size(type);
  std::string s(n, '\0');
  H5Id mem(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(mem, n);
  if (H5Aread(attr, mem, s.data()) < 0) return {};
  while (!s.empty() && s.back() == '\0') s.pop_back();
  return s;
}

std::string read_string_set(hid_t loc, const char* name) {
  if (H5Lexists(loc, name, H5P_DEFAULT) <= 0) return {};
  H5Id set(H5Dopen2(loc, name, H5P_DEFAULT), H5Dclose);
  if (!set.ok()) return {};
  H5Id type(H5Dget_type(set), H5Tclose);
  if (H5Tget_class(type) != H5T_STRING) return {};
  if (H5Tis_variable_str(type) > 0) {
    H5Id mem(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(mem, H5T_VARIABLE);
    H5Id space(H5Dget_space(set), H5Sclose);
    if (H5Sget_simple_extent_npoints(space) != 1) return {};
    char* p = nullptr;
    if (H5Dread(set, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, &p) < 0 || p == nullptr) return {};
    std::string s(p);
    H5free_memory(p);
    return s;
  }
  const std::size_t n = H5Tget_size(type);
  std::string s(n, '\0');
  H5Id mem(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(mem, n);
  H5Tset_strpad(mem, H5T_STR_NULLPAD);
  if (H5Dread(set, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, s.data()) < 0) return {};
  while (!s.empty() && s.back() == '\0') s.pop_back();
  return s;
}

std::optional<double> read_number_attr(hid_t loc, const char* name) {
  if (H5Aexists(loc, name) <= 0) return std::nullopt;
  H5Id attr(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
  if (!attr.ok()) return std::nullopt;
  H5Id space(H5Aget_space(attr), H5Sclose);
  H5Id type(H5Aget_type(attr), H5Tclose);
  const H5T_class_t cls = H5Tget_class(type);
  if (H5Sget_simple_extent_npoints(space) != 1 || (cls != H5T_INTEGER && cls != H5T_FLOAT)) return std::nullopt;
  double v = 0;
  if (H5Aread(attr, H5T_NATIVE_DOUBLE, &v) < 0) return std::nullopt;
  return v;
}

std::vector<std::string> link_names(hid_t group) {
  std::vector<std::string> out;
  H5G_info_t info{};
  if (H5Gget_info(group, &info) < 0) return out;
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    const ssize_t len = H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
    if (len <= 0) continue;
    std::string name(static_cast<std::size_t>(len) + 1, '\0');
    H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(), name.size(), H5P_DEFAULT);
    name.resize(static_cast<std::size_t>(len));
    out.push_back(std::move(name));
  }
  return out;
}

}  // namespace ccmpd::io
