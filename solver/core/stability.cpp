#include "core/stability.hpp"

#include <cmath>
#include <limits>

namespace ccmpd {

using nlohmann::json;

double e_r_rounding_floor(double abs_terms, double sum_abs_F, std::size_t row_terms) {
  if (!(sum_abs_F > 0.0)) return 0.0;
  const double eps = std::numeric_limits<double>::epsilon();
  return static_cast<double>(row_terms + 3) * eps * abs_terms / sum_abs_F;
}

json no_solve_numerics(const std::vector<double>& abs_terms, const std::vector<double>& sum_abs_F, std::size_t row_terms) {
  json floors = json::array();
  for (std::size_t k = 0; k < abs_terms.size() && k < sum_abs_F.size(); ++k)
    floors.push_back(e_r_rounding_floor(abs_terms[k], sum_abs_F[k], row_terms));
  return {{"solve", false},
          {"condition_estimate", "not applicable: F = K u is evaluated, no system is solved"},
          {"residual", nullptr},
          {"refinements", 0},
          {"row_terms", row_terms},
          {"e_r_floor", floors}};
}

json solve_numerics(double min_rcond, double worst_residual, int refinements, int max_refinements_one_solve,
                    double residual_tol, double min_rcond_allowed) {
  return {{"solve", true},
          {"condition_estimate", "UMFPACK rcond (min |U_ii| / max |U_ii|), smallest over the factorizations"},
          {"rcond", min_rcond},
          {"residual", worst_residual},
          {"residual_tol", residual_tol},
          {"min_rcond_allowed", min_rcond_allowed},
          {"refinements", refinements},
          {"max_refinements_one_solve", max_refinements_one_solve}};
}

}  // namespace ccmpd
