#pragma once
// What a result says about its own numerics (docs/stability.md): for the reaction checks
// (F = K u, nothing solved) the rounding floor of e_r; for the scenes that solve, the condition
// estimate, the relative residual and the refinement steps. Pure functions.
#include <nlohmann/json.hpp>

#include <cstddef>
#include <vector>

namespace ccmpd {

/// Rounding floor of e_r for F = K u evaluated in double precision: each F_i is a sum of at most
/// `row_terms` products, so |fl(F_i) - F_i| <= (row_terms + 3) eps sum_j |K_ij u_j| (the +3 covers
/// the rounding of u and of the entries); summed over i and divided by sum_i |F_i|. 0 when F = 0.
double e_r_rounding_floor(double abs_terms, double sum_abs_F, std::size_t row_terms);

/// The "numerics" block of a reaction check: no solve (so no condition estimate, residual or
/// refinement applies), and the rounding floor of e_r per component. abs_terms[k] =
/// sum_i sum_j |K_ij u_j| over the rows of component k.
nlohmann::json no_solve_numerics(const std::vector<double>& abs_terms, const std::vector<double>& sum_abs_F,
                                 std::size_t row_terms);
inline nlohmann::json no_solve_numerics(double abs_terms, double sum_abs_F, std::size_t row_terms) {
  return no_solve_numerics(std::vector<double>{abs_terms}, std::vector<double>{sum_abs_F}, row_terms);
}

/// The "numerics" block of a scene that solves K u = f: UMFPACK's reciprocal condition estimate
/// (smallest over the factorizations), the worst relative residual ||K u - f|| / ||f|| and the
/// refinement steps taken (total and most in one solve), with the tolerances they were held to.
nlohmann::json solve_numerics(double min_rcond, double worst_residual, int refinements, int max_refinements_one_solve,
                              double residual_tol, double min_rcond_allowed);

}  // namespace ccmpd
