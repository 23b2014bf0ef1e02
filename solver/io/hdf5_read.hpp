#pragma once
// Small HDF5 pieces shared by the readers of result files: the engine's (io/result_file.cpp) and
// the service's reader of stored files old and new (server/store/h5_result.cpp).
#include <hdf5.h>

#include <optional>
#include <string>
#include <vector>

namespace ccmpd::io {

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

/// A string attribute (fixed or variable length, as h5py writes by default); empty when absent.
std::string read_string_attr(hid_t loc, const char* name);
/// A scalar string dataset (fixed or variable length); empty when absent.
std::string read_string_set(hid_t loc, const char* name);
/// A scalar numeric attribute; nothing when absent, not a number or not scalar.
std::optional<double> read_number_attr(hid_t loc, const char* name);
/// The names of a group's links, in name order.
std::vector<std::string> link_names(hid_t group);

}  // namespace ccmpd::io
