// Benchmark: matrix-free K u against assembled CSR K (+ one SpMV) for the 1D coupled bar.
// Decides the default operator of imposed-displacement scenes. Prints one line per case.
#include <chrono>
#include <cstdio>
#include <string>

#include "scenes/bar1d.hpp"
#include "scenes/run.hpp"
#include "spec/spec.hpp"

using namespace ccmpd;

namespace {

double best_of(int reps, auto&& fn) {
  double best = 1e300;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    fn();
    best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  const double nodes = argc > 1 ? std::stod(argv[1]) : 2e6;
  std::printf("%-10s %4s %12s %14s %14s %14s\n", "nodes", "m", "pd_nodes", "matrix_free_s", "assemble_s", "spmv_s");
  for (double m : {3.0, 6.0, 12.0}) {
    const double L = nodes - 1;
    nlohmann::json doc = {{"scene", "bar1d"}, {"grid", {{"length", L}, {"dx", 1.0}}}, {"m", m},
                          {"pd_region", {{"min", {0.25 * L}}, {"max", {0.75 * L}}}}, {"material", {{"E", 1.0}}},
                          {"displacement", {{"u", {"1e-4*x"}}}}};
    auto spec = parse_spec(doc);
    if (!spec) { std::fprintf(stderr, "%s", format_errors(spec.errors()).c_str()); return 1; }
    const auto model = bar1d::Model::from_spec(*spec);
    std::vector<double> u(model.nodes());
    for (std::size_t i = 0; i < u.size(); ++i) u[i] = 1e-4 * static_cast<double>(i) + 1e-6 * static_cast<double>(i % 7);
    std::vector<double> F;
    const double t_free = best_of(5, [&] { F = bar1d::apply_stiffness(model, u); });
    Eigen::SparseMatrix<double, Eigen::RowMajor> K;
    const double t_asm = best_of(3, [&] { K = bar1d::assemble_stiffness(model); });
    Eigen::Map<const Eigen::VectorXd> uv(u.data(), static_cast<Eigen::Index>(u.size()));
    Eigen::VectorXd Fk;
    const double t_spmv = best_of(5, [&] { Fk = K * uv; });
    std::size_t pd = 0;
    for (auto k : model.kind) pd += k == NodeKind::pd;
    std::printf("%-10.0f %4.0f %12zu %14.4f %14.4f %14.4f\n", nodes, m, pd, t_free, t_asm, t_spmv);
  }
  return 0;
}
