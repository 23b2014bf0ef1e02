#include "linalg/constraints.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace ccmpd {

std::size_t nearest_node(const UniformGrid& grid, double x, double y) {
  auto axis = [&](double v, std::size_t n) {
    const double k = std::round(v / grid.dx);
    return static_cast<std::size_t>(std::clamp(k, 0.0, static_cast<double>(n - 1)));
  };
  return grid.index(axis(x, grid.n[0]), axis(y, grid.n[1]));
}

std::vector<std::size_t> nodes_in_box(const UniformGrid& grid, std::array<double, 2> min, std::array<double, 2> max) {
  const double tol = 1e-9 * grid.dx;
  std::vector<std::size_t> out;
  for (std::size_t j = 0; j < grid.n[1]; ++j)
    for (std::size_t i = 0; i < grid.n[0]; ++i) {
      const double x = grid.coord(i), y = grid.coord(j);
      if (x >= min[0] - tol && x <= max[0] + tol && y >= min[1] - tol && y <= max[1] + tol) out.push_back(grid.index(i, j));
    }
  return out;
}

void constrain(std::vector<DofConstraint>& out, const std::vector<std::size_t>& nodes, int component, double value) {
  for (auto p : nodes) out.push_back({2 * p + static_cast<std::size_t>(component), value});
}

Outcome<ConstrainedSystem> reduce(const CsrMatrix& K, const std::vector<DofConstraint>& constraints) {
  const auto n = static_cast<std::size_t>(K.rows());
  ConstrainedSystem s;
  s.constraints = constraints;
  std::vector<long> con_of_dof(n, -1);
  for (std::size_t c = 0; c < constraints.size(); ++c) {
    const auto d = constraints[c].dof;
    if (d >= n) return Error{"", "constraint on a dof outside the system", ErrorKind::internal};
    if (con_of_dof[d] >= 0) return Error{"", "dof " + std::to_string(d) + " is constrained twice", ErrorKind::internal};
    con_of_dof[d] = static_cast<long>(c);
  }
  s.free_of_dof.assign(n, -1);
  for (std::size_t d = 0; d < n; ++d)
    if (con_of_dof[d] < 0) {
      s.free_of_dof[d] = static_cast<long>(s.free_dofs.size());
      s.free_dofs.push_back(d);
    }
  const auto nf = static_cast<Eigen::Index>(s.free_dofs.size());
  // Row by row: the column order of K (ascending) is kept in both blocks.
  std::vector<int> ff_outer(s.free_dofs.size() + 1, 0), fc_outer(s.free_dofs.size() + 1, 0);
  std::vector<int> ff_inner, fc_inner;
  std::vector<double> ff_val, fc_val;
  ff_inner.reserve(static_cast<std::size_t>(K.nonZeros()));
  ff_val.reserve(static_cast<std::size_t>(K.nonZeros()));
  for (std::size_t r = 0; r < s.free_dofs.size(); ++r) {
    const auto row = static_cast<Eigen::Index>(s.free_dofs[r]);
    for (CsrMatrix::InnerIterator it(K, row); it; ++it) {
      const auto col = static_cast<std::size_t>(it.col());
      if (s.free_of_dof[col] >= 0) {
        ff_inner.push_back(static_cast<int>(s.free_of_dof[col]));
        ff_val.push_back(it.value());
      } else {
        fc_inner.push_back(static_cast<int>(con_of_dof[col]));
        fc_val.push_back(it.value());
      }
    }
    ff_outer[r + 1] = static_cast<int>(ff_inner.size());
    fc_outer[r + 1] = static_cast<int>(fc_inner.size());
  }
  auto build = [](CsrMatrix& M, Eigen::Index rows, Eigen::Index cols, const std::vector<int>& o, const std::vector<int>& in,
                  const std::vector<double>& v) {
    M.resize(rows, cols);
    M.resizeNonZeros(static_cast<Eigen::Index>(in.size()));
    std::copy(o.begin(), o.end(), M.outerIndexPtr());
    std::copy(in.begin(), in.end(), M.innerIndexPtr());
    std::copy(v.begin(), v.end(), M.valuePtr());
  };
  build(s.Kff, nf, nf, ff_outer, ff_inner, ff_val);
  build(s.Kfc, nf, static_cast<Eigen::Index>(constraints.size()), fc_outer, fc_inner, fc_val);
  // Fc blocks: columns within a row follow K's column order, not constraint order; sort them.
  for (Eigen::Index r = 0; r < nf; ++r) {
    int* b = s.Kfc.innerIndexPtr() + s.Kfc.outerIndexPtr()[r];
    int* e = s.Kfc.innerIndexPtr() + s.Kfc.outerIndexPtr()[r + 1];
    double* vb = s.Kfc.valuePtr() + s.Kfc.outerIndexPtr()[r];
    for (int* p = b + 1; p < e; ++p)  // insertion sort: a row has few constrained columns
      for (int* q = p; q > b && *(q - 1) > *q; --q) {
        std::swap(*(q - 1), *q);
        std::swap(vb[q - 1 - b], vb[q - b]);
      }
  }
  return s;
}

std::vector<double> reduced_rhs(const ConstrainedSystem& sys, double scale, const std::vector<double>& f_free) {
  Eigen::VectorXd uc(static_cast<Eigen::Index>(sys.constraints.size()));
  for (std::size_t c = 0; c < sys.constraints.size(); ++c) uc[static_cast<Eigen::Index>(c)] = scale * sys.constraints[c].value;
  const Eigen::VectorXd r = -(sys.Kfc * uc);
  std::vector<double> out(r.data(), r.data() + r.size());
  if (!f_free.empty())
    for (std::size_t k = 0; k < out.size(); ++k) out[k] += f_free[k];
  return out;
}

std::vector<double> expand(const ConstrainedSystem& sys, const std::vector<double>& u_free, double scale, std::size_t ndofs) {
  std::vector<double> u(ndofs, 0.0);
  for (std::size_t k = 0; k < sys.free_dofs.size(); ++k) u[sys.free_dofs[k]] = u_free[k];
  for (const auto& c : sys.constraints) u[c.dof] = scale * c.value;
  return u;
}

std::vector<double> apply_operator(const CsrMatrix& K, const std::vector<double>& u) {
  Eigen::Map<const Eigen::VectorXd> U(u.data(), static_cast<Eigen::Index>(u.size()));
  const Eigen::VectorXd F = K * U;
  return {F.data(), F.data() + F.size()};
}

}  // namespace ccmpd
