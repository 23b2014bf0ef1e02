#pragma once
// Linearized ordinary state-based peridynamics (LPS, Silling 2010; Sarego et al. 2016) in 2D plane
// stress on a uniform grid, coupled to Q4 FEM by the rule of solver/coupling.hpp, with bonds that
// can break. Laws are small pure functions; the assembler loops and scatters.
//
// Discretization (the spec contract's state-based coupling convention): family of node i = every
// node whose square cell meets the disk of radius delta, partial areas A_j^(i) (partial_area.hpp),
// A_i = dx^2, thickness h;
//   m_i     = sum_j omega |xi|^2 A_j^(i)                                   (weighted volume)
//   theta_i = (2/m_i) sum_j omega |xi| e_ij A_j^(i),   e_ij = M_ij . (u_j - u_i)  (dilatation)
//   t_ij    = (2 kappa'/m_i) omega theta_i |xi| + (8 mu/m_i) omega (e_ij - theta_i |xi|/2)
//   f_i     = h A_i sum_j (t_ij + t_ji) M_ij A_j^(i)   (PD rows only),   F_i = -f_i = (K u)_i
// with kappa' = E/(2(1 - nu)), mu = E/(2(1 + nu)). t_ji uses theta_j over j's own family (FEM and
// PD nodes alike, same partial areas), so a PD row reaches nodes up to 2 delta away. Broken bonds
// (and bonds cut by a pre-crack) leave every sum: m, theta and f.
#include <array>
#include <cstdint>
#include <vector>

#include "laws/state_based_law.hpp"
#include "mesh/grid.hpp"
#include "mesh/partial_area.hpp"
#include "linalg/sparse_solver.hpp"

namespace ccmpd::lps {

/// 2D plane-stress bulk modulus kappa' = E / (2 (1 - nu)) (Le et al. 2014).
inline double bulk_modulus_2d(double E, double nu) { return E / (2.0 * (1.0 - nu)); }

// The LPS law is laws/state_based_law.hpp (lps_law::force_scalar<2> etc.).
using lps_law::shear_modulus;
using lps_law::weighted_volume_term;
/// Critical stretch of the 2D state-based model from the fracture energy (Madenci & Oterkus 2014,
/// "Peridynamic Theory and Its Applications", sec. 6 (plane stress): the work to break every bond
/// that crosses a unit crack length): s0 = sqrt(G0 / ((6/pi mu + 16/(9 pi^2) (kappa' - 2 mu)) delta)).
/// For nu = 1/3 (kappa' = 2 mu) it equals the bond-based s0 = sqrt(4 pi G0 / (9 E delta)).
double critical_stretch(double G0, double E, double nu, double delta);

/// 2D plane-stress bond-based critical stretch s0 = sqrt(4 pi G0 / (9 E delta)).
double critical_stretch_bond_based(double G0, double E, double delta);

/// The coupled 2D model (Q4 FEM rows, LPS PD rows) on a uniform grid with a bond state.
struct Model {
  static constexpr std::size_t dim = 2;
  UniformGrid grid;
  double E = 1.0, nu = 0.25, thickness = 1.0, delta = 1.0, omega = 1.0;
  double kappa = 0.0, mu = 0.0;
  std::vector<StencilEntry> stencil;   // family offsets and partial areas (translation-invariant)
  std::vector<int> opposite;           // stencil index of the offset -(di, dj)
  std::vector<double> r, Mx, My;       // |xi| and M = xi/|xi| per stencil entry
  std::vector<std::uint8_t> alive;     // nodes * S: bond (p, s) exists (inside the grid, not cut/broken)
  std::vector<NodeKind> kind;          // per node
  std::vector<std::uint8_t> cell_active;  // (nx-1)(ny-1) Q4 cells (0: removed, e.g. the pre-crack notch)
  std::array<double, 64> ke{};         // Q4 plane-stress stiffness (q4_element.hpp)
  std::vector<double> mvol;            // m_p over alive bonds

  /// All FEM, every cell active, every bond inside the grid alive.
  static Model make(const UniformGrid& grid, double E, double nu, double thickness, double delta, double omega = 1.0);
  std::size_t nodes() const { return grid.nodes(); }
  std::size_t S() const { return stencil.size(); }
  std::size_t nx() const { return grid.n[0]; }
  std::size_t ny() const { return grid.n[1]; }
  double x(std::size_t p) const { return grid.coord(p % grid.n[0]); }
  double y(std::size_t p) const { return grid.coord(p / grid.n[0]); }
  /// Family node of bond (p, s), or -1 outside the grid.
  long neighbour(std::size_t p, std::size_t s) const;
  /// Bond (p, s) exists (inside the grid, not cut or broken).
  bool bond_alive(std::size_t p, std::size_t s) const { return alive[p * S() + s] != 0; }
  /// Index of node p's first bond in `alive` (every node has a row of S bonds).
  long bond_row(std::size_t p) const { return static_cast<long>(p * S()); }
  /// Removes bond (p, s) and its twin from every sum (updates m of both ends).
  void cut(std::size_t p, std::size_t s);
  /// Recomputes every m_p from the alive bonds.
  void update_weighted_volumes();
  double area() const { return grid.dx * grid.dx; }
};

/// Position of node p (for the near-null space of the distributed solver).
inline std::array<double, 2> node_position(const Model& m, std::size_t p) { return {m.x(p), m.y(p)}; }

/// Linearized stretch of bond (p, s): M . (u_q - u_p) / |xi|.
double bond_stretch(const Model& m, const std::vector<double>& u, std::size_t p, std::size_t s);

/// Dilatation theta_p for every node from the laws above (alive bonds only).
std::vector<double> dilatations(const Model& m, const std::vector<double>& u);

/// F = -f: the external nodal force that balances the internal forces (FEM rows: Q4 elements of
/// active cells; PD rows: the state-based force density above), evaluated from the laws, without K.
std::vector<double> reactions_from_laws(const Model& m, const std::vector<double>& u);

/// One 2x2 block of node p's rows of K: F_p += b (u_q), b row-major (b[0] b[1]; b[2] b[3]).
struct RowBlock {
  std::size_t q;
  double b[4];
};

/// Node p's two rows of K (dofs 2p, 2p+1) as blocks in ascending q, duplicates summed: the law
/// visited for one row (FEM or PD by the coupling rule). assemble() is this for every node.
void assemble_row(const Model& m, std::size_t p, std::vector<RowBlock>& row);

/// The linear coupled stiffness K (F = K u), CSR written row by row.
CsrMatrix assemble(const Model& m);

/// F = K u of the coupled state-based model for a displacement imposed on every node, without
/// forming K: the entry point for plate2d with pd_model.type = "state_based" (contract: same
/// family and partial areas as bond-based, omega = 1, no gamma). kind: FEM/PD per node.
std::vector<double> imposed_displacement_reactions(const UniformGrid& grid, const std::vector<NodeKind>& kind, double E,
                                                   double nu, double thickness, double delta, const std::vector<double>& u);

/// Strain energy density W of node p from the laws (alive bonds), for patch/energy checks.
double node_energy_density(const Model& m, const std::vector<double>& u, std::size_t p);

}  // namespace ccmpd::lps
