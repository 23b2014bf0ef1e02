#pragma once
// Linearized ordinary state-based peridynamics in 3D (LPS, Silling 2010; Sarego et al. 2016),
// coupled to Hex8 FEM on a structured (graded) hex mesh by the rule of solver/coupling.hpp, with
// bonds that can break (Ongaro et al. 2021, section 5.2).
//
// Discretization: the meshfree scheme of Silling & Askari 2005 [44] on the uniform core of the
// mesh, with FULL volumes (the paper's choice): the family of node i is every active core node j
// with |xi_ij| <= delta, V_j = dx^3 for every family member, V_i = dx^3 (no partial-volume
// correction, no surface correction);
//   m_i     = sum_j omega |xi|^2 V_j                                  (weighted volume)
//   theta_i = (3/m_i) sum_j omega |xi| e_ij V_j,  e_ij = M_ij . (u_j - u_i)   (dilatation)
//   t_ij    = (3 kappa/m_i) omega theta_i |xi| + (15 mu/m_i) omega (e_ij - theta_i |xi|/3)
//   f_i     = V_i sum_j (t_ij + t_ji) M_ij V_j   (PD rows only),   F_i = -f_i = (K u)_i
// with kappa = E/(3(1 - 2 nu)), mu = E/(2(1 + nu)), omega = 1 unless given. t_ji uses theta_j over
// j's own family (FEM and PD nodes alike, the spec contract's state-based coupling convention), so
// a PD row reaches nodes up to 2 delta away. Broken bonds and bonds cut by a notch leave every sum.
#include <array>
#include <cstdint>
#include <functional>
#include <vector>

#include "laws/state_based_law.hpp"
#include "mesh/grid.hpp"
#include "mesh/mesh3d.hpp"
#include "linalg/sparse_solver.hpp"

namespace ccmpd::lps3d {

/// 3D bulk modulus kappa = E / (3 (1 - 2 nu)).
inline double bulk_modulus(double E, double nu) { return E / (3.0 * (1.0 - 2.0 * nu)); }

// The LPS law is laws/state_based_law.hpp (lps_law::force_scalar<3> etc.).
using lps_law::shear_modulus;
using lps_law::weighted_volume_term;
/// Critical stretch of the 3D state-based (LPS) model from the fracture energy: the work to break
/// every bond crossing a unit crack area (Madenci & Oterkus 2014, "Peridynamic Theory and Its
/// Applications", sec. 6.2.1): s0 = sqrt(G0 / ((3 mu + (3/4)^4 (kappa - 5 mu/3)) delta)).
/// For nu = 1/4 (kappa = 5 mu/3) it equals the bond-based s0 = sqrt(5 G0 / (9 kappa delta)).
double critical_stretch(double G0, double E, double nu, double delta);

/// 3D bond-based critical stretch s0 = sqrt(5 G0 / (9 kappa delta)) (Silling & Askari 2005).
double critical_stretch_bond_based(double G0, double E, double nu, double delta);

/// Family offsets of the cubic lattice: every (di, dj, dk) != 0 with |(di, dj, dk)| dx <= delta.
struct Stencil {
  std::vector<std::array<int, 3>> off;
  std::vector<double> r;                   // |xi|
  std::vector<std::array<double, 3>> M;    // xi / |xi|
  std::vector<int> opposite;               // index of -off
  std::size_t size() const { return off.size(); }
};
Stencil make_stencil(double delta, double dx);

/// Node p's rows depend on the dilatation theta_k through the 3-vector a: F_p += a theta_k.
struct DilatationWeight {
  std::size_t k;
  std::array<double, 3> a;
};
/// One term of a dilatation: theta_k += g . u_l (g a 3-vector over l's dofs).
struct DilatationTerm {
  std::size_t l;
  std::array<double, 3> g;
};

/// The coupled 3D model: Hex8 FEM rows, LPS PD rows, bonds on the uniform core of the mesh.
struct Model {
  static constexpr std::size_t dim = 3;
  // Its rows split as L + H G (assemble_row_split, dilatation_terms).
  using Weight = DilatationWeight;
  using Term = DilatationTerm;
  mesh3d::HexMesh mesh;
  double E = 1.0, nu = 0.25, delta = 1.0, omega = 1.0;
  double kappa = 0.0, mu = 0.0, V = 1.0;     // V = dx^3 (full volumes)
  Stencil stencil;
  std::vector<NodeKind> kind;                // per mesh node
  std::vector<std::uint8_t> cell_active;     // per cell (0: removed, e.g. the notch)
  std::vector<std::uint8_t> node_active;     // per node: corner of at least one active cell
  std::vector<int> cell_ke;                  // per cell: index into ke
  std::vector<std::array<double, 576>> ke;   // Hex8 stiffness per distinct cell shape
  std::array<std::size_t, 3> nc{};           // core nodes per axis
  std::vector<std::uint8_t> alive;           // core nodes * S: bond exists (active, not cut/broken)
  std::vector<double> mvol;                  // m per core node over alive bonds
  std::vector<double> initial_bond_volume;   // per core node: sum of V over the initial bonds

  /// All FEM; cells active where `cell_removed` is false; bonds between active core nodes alive
  /// unless `bond_cut(x_p, x_q)` says a notch cuts them.
  static Model make(const mesh3d::HexMesh& mesh, double E, double nu, double delta, double omega,
                    const std::function<bool(std::size_t cell)>& cell_removed,
                    const std::function<bool(const std::array<double, 3>&, const std::array<double, 3>&)>& bond_cut);

  std::size_t nodes() const { return mesh.nodes(); }
  std::size_t S() const { return stencil.size(); }
  /// Core-local index of node p, or -1 outside the core.
  long core(std::size_t p) const;
  /// Mesh node of bond s of core node c (core-local), or -1 (outside the core or inactive).
  long neighbour(std::size_t p, std::size_t s) const;
  bool bond_alive(std::size_t p, std::size_t s) const;
  /// Index of node p's first bond in `alive`, or -1 outside the core (no bonds).
  long bond_row(std::size_t p) const {
    const long c = core(p);
    return c < 0 ? -1 : c * static_cast<long>(S());
  }
  double weighted_volume(std::size_t p) const;
  /// Removes bond (p, s) and its twin from every sum (m of both ends updated).
  void cut(std::size_t p, std::size_t s);
  /// 1 - (alive bond volume)/(initial bond volume) per node (0 outside the core).
  std::vector<double> damage() const;
};

/// Position of node p (for the near-null space of the distributed solver).
inline std::array<double, 3> node_position(const Model& m, std::size_t p) { return m.mesh.x(p); }

/// Linearized stretch of bond (p, s): M . (u_q - u_p) / |xi|.
double bond_stretch(const Model& m, const std::vector<double>& u, std::size_t p, std::size_t s);

/// Dilatation of node p from the law above (alive bonds; 0 outside the core).
double dilatation(const Model& m, const std::vector<double>& u, std::size_t p);

/// F = -f from the laws, without K: Hex8 element forces in FEM rows, the state-based force
/// density in PD rows.
std::vector<double> reactions_from_laws(const Model& m, const std::vector<double>& u);

/// One 3x3 block of node p's rows of K: F_p += b (u_q), b row-major (row component, column component).
struct RowBlock {
  std::size_t q;
  std::array<double, 9> b;
};
/// Node p's three rows of K (dofs 3p .. 3p+2) as blocks in ascending q, duplicates summed: the law
/// visited for one row (FEM or PD by the coupling rule). assemble() is this for every node.
void assemble_row(const Model& m, std::size_t p, std::vector<RowBlock>& row);
/// The coupled stiffness K (F = K u, 3 dofs per mesh node), CSR written row by row.
CsrMatrix assemble(const Model& m);

/// Node p's three rows split as K = L + H G, the PD rows' dilatation terms kept apart (they bring
/// the 2 delta reach of a state-based row: 2/3 of its entries on the full Brokenshire model).
/// `local`: the blocks of L (the FEM blocks and the PD pair terms, ascending q, duplicates summed);
/// `weights`: H, the row's weights on the dilatations (ascending k; empty for a FEM row). With G's
/// rows from dilatation_terms, L + H G is assemble_row's K to rounding.
void assemble_row_split(const Model& m, std::size_t p, std::vector<RowBlock>& local, std::vector<DilatationWeight>& weights);
/// theta_k as terms over the displacements: G's row k (ascending l, k's own term included);
/// empty outside the core or where m_k = 0.
void dilatation_terms(const Model& m, std::size_t k, std::vector<DilatationTerm>& terms);

/// Strain energy density W of core node p from the laws (alive bonds).
double node_energy_density(const Model& m, const std::vector<double>& u, std::size_t p);

}  // namespace ccmpd::lps3d
