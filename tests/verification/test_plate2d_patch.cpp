// Verification tier for plate2d: patch tests (rigid motions, uniform and general linear strain) for
// m = 3 ... 8, operator consistency (matrix-free, visitor, CSR), the out-of-balance map identity,
// and the semantic checks.
#include <cmath>
#include <sstream>

#include "core/expression.hpp"
#include "output.hpp"
#include "scenes/plate2d.hpp"
#include "test_support.hpp"

using namespace ccmpd;
using ccmpd::testing::parse_or_fail;
using ccmpd::testing::run_or_fail;
using nlohmann::json;

namespace {

json plate_spec(double m, const std::string& u1, const std::string& u2, double dx = 0.25) {
  return json{{"scene", "plate2d"},
              {"grid", {{"size", {24, 34}}, {"dx", dx}}},
              {"m", m},
              {"pd_region", {{"min", {8, 14}}, {"max", {18, 24}}}},
              {"material", {{"E", 1.0}, {"nu", 1.0 / 3.0}, {"thickness", 1.0}}},
              {"pd_model", {{"type", "bond_based"}, {"alpha", 3}}},
              {"displacement", {{"u", {u1, u2}}, {"params", json::object()}}}};
}

bool on_plate_boundary(const Result& r, std::size_t p, double Lx, double Ly) {
  const double x = r.coordinates[2 * p], y = r.coordinates[2 * p + 1], tol = 1e-9;
  return x < tol || y < tol || x > Lx - 0.25 - tol || y > Ly - 0.25 - tol;
}

struct Patch { const char* name; const char* u1; const char* u2; bool rigid; };
const Patch patches[] = {
    {"translation", "2e-3", "-1e-3", true},
    {"rotation", "-1e-4*y", "1e-4*x", true},
    {"uniform strain", "1e-3*x", "-5e-4*y", false},
    {"general linear", "1e-3 + 2e-4*x - 3e-4*y", "-2e-3 + 5e-4*x + 7e-4*y", false},
};

}  // namespace

TEST(Plate2dPatch, LinearFieldsLoadOnlyThePlateBoundary) {
  for (int m = 3; m <= 8; ++m)
    for (const auto& pt : patches) {
      const Result r = run_or_fail(parse_or_fail(plate_spec(m, pt.u1, pt.u2)));
      double interior = 0, boundary = 0;
      for (std::size_t p = 0; p < r.nodes; ++p) {
        const double f = std::hypot(r.reactions[2 * p], r.reactions[2 * p + 1]);
        (on_plate_boundary(r, p, 24, 34) ? boundary : interior) = std::fmax(on_plate_boundary(r, p, 24, 34) ? boundary : interior, f);
      }
      if (pt.rigid) {
        // No strain, no force anywhere (rounding of E |u| sized terms only).
        EXPECT_LT(std::fmax(interior, boundary), 1e-15) << pt.name << " m = " << m;
      } else {
        EXPECT_GT(boundary, 1e-5) << pt.name << " m = " << m;
        EXPECT_LE(interior, 1e-12 * boundary) << pt.name << " m = " << m;
        EXPECT_LE(r.e_r[0], 1e-11) << pt.name << " m = " << m;
        EXPECT_LE(r.e_r[1], 1e-11) << pt.name << " m = " << m;
      }
      EXPECT_TRUE(r.warnings.empty()) << pt.name;
    }
}

TEST(Plate2dPatch, StraightInterfaceBalancesOnlyWithTheFullPrecisionGamma) {
  // Case I (a field linear across part of the lower interface): balanced to rounding with gamma
  // "auto"; with the 10 printed digits of gamma the imbalance is ~5e-12 (issue 3).
  json spec = ccmpd::testing::load_json("jobs/plate2d/case_I.json");
  const Result a = run_or_fail(parse_or_fail(spec));
  EXPECT_LT(a.e_r[1], 1e-13);
  spec["pd_model"]["gamma"] = 0.9784710341;
  const Result b = run_or_fail(parse_or_fail(spec));
  EXPECT_GT(b.e_r[1], 1e-12);
  EXPECT_LT(b.e_r[1], 1e-10);
  // Up to m = 5 the families of the lowest PD row (y = 14) end at y = 14 - delta >= Y1 = 12.75,
  // where the field is still linear; beyond, they cross the kink at Y1 and the balance is lost.
  for (int m = 4; m <= 5; ++m) {
    spec["pd_model"]["gamma"] = "auto";
    spec["m"] = m;
    EXPECT_LT(run_or_fail(parse_or_fail(spec)).e_r[1], 1e-13) << "m = " << m;
  }
}

TEST(Plate2dPatch, PoissonRatioOtherThanOneThirdWarns) {
  json spec = ccmpd::testing::load_json("jobs/plate2d/case_I.json");
  spec["material"]["nu"] = 0.25;
  const Result r = run_or_fail(parse_or_fail(spec));
  ASSERT_EQ(r.warnings.size(), 1u);
  EXPECT_NE(r.warnings[0].find("nu = 1/3"), std::string::npos);
  EXPECT_GT(r.e_r[1], 1e-4);  // the tractions no longer balance across the straight interface
}

TEST(Plate2dOperator, MatrixFreeVisitorAndCsrAgree) {
  // A small plate with every kind of row: plate edges, FEM, PD, interface; m = 3 and 4.5.
  for (double m : {3.0, 4.5}) {
    json doc = plate_spec(m, "sin(0.3*x)*y*1e-3", "(x-3)^2*1e-4 + cos(y)*1e-3", 0.25);
    doc["grid"]["size"] = {8, 9};
    doc["pd_region"] = {{"min", {2.5, 2.25}}, {"max", {5.5, 6.5}}};
    const Spec spec = parse_or_fail(doc);
    const auto model = plate2d::model_from_spec(spec, 0.97);
    auto field = ExpressionField::compile(spec.displacement.u, spec.displacement.params);
    std::vector<double> u(2 * model.nodes());
    for (std::size_t p = 0; p < model.nodes(); ++p) {
      u[2 * p] = field->value(0, model.x(p), model.y(p));
      u[2 * p + 1] = field->value(1, model.x(p), model.y(p));
    }
    const auto fast = plate2d::apply_stiffness(model, u);
    const auto ref = plate2d::apply_stiffness_reference(model, u);
    const auto K = plate2d::assemble_stiffness(model);
    const Eigen::VectorXd Ku = K * Eigen::Map<const Eigen::VectorXd>(u.data(), static_cast<Eigen::Index>(u.size()));
    double scale = 0;
    for (double v : ref) scale = std::fmax(scale, std::fabs(v));
    ASSERT_GT(scale, 0);
    for (std::size_t k = 0; k < u.size(); ++k) {
      EXPECT_NEAR(fast[k], ref[k], 1e-13 * scale) << k;
      EXPECT_NEAR(Ku[static_cast<Eigen::Index>(k)], ref[k], 1e-13 * scale) << k;
    }
    // CSR: rows sorted, no duplicate columns; the FEM and PD rows both annihilate translations.
    for (Eigen::Index r = 0; r < K.outerSize(); ++r) {
      double rowsum = 0, rowabs = 0;
      int last = -1;
      for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(K, r); it; ++it) {
        EXPECT_GT(it.col(), last);
        last = static_cast<int>(it.col());
        if (it.col() % 2 == r % 2) rowsum += it.value();
        rowabs += std::fabs(it.value());
      }
      EXPECT_LT(std::fabs(rowsum), 1e-13 * rowabs) << "row " << r;
    }
  }
}

TEST(Plate2dOutOfBalanceMap, SumsToSumFAndLivesOnTheInterface) {
  for (const char* job : {"jobs/plate2d/case_II.json", "jobs/plate2d/case_III.json"}) {
    const Result r = ccmpd::testing::run_job(job);
    ASSERT_EQ(r.node_out_of_balance.size(), 2 * r.nodes);
    double sum[2] = {0, 0};
    for (std::size_t p = 0; p < r.nodes; ++p) {
      sum[0] += r.node_out_of_balance[2 * p];
      sum[1] += r.node_out_of_balance[2 * p + 1];
      const double x = r.coordinates[2 * p], y = r.coordinates[2 * p + 1];
      // Gamma is the square [7.875, 18.125] x [13.875, 24.125]; shares lie within delta + dx of it.
      const double dist = std::fmax(std::fmax(7.875 - x, x - 18.125), std::fmax(13.875 - y, y - 24.125));
      if (std::fabs(dist) > 0.75 + 0.25 + 1e-9) {  // Chebyshev distance to Gamma beyond delta + dx
        EXPECT_EQ(r.node_out_of_balance[2 * p], 0.0) << job << " node " << p;
        EXPECT_EQ(r.node_out_of_balance[2 * p + 1], 0.0) << job << " node " << p;
      }
    }
    for (int k = 0; k < 2; ++k) EXPECT_NEAR(sum[k], r.sum_F[static_cast<std::size_t>(k)], 1e-14 + 1e-12 * r.sum_abs_F[static_cast<std::size_t>(k)]) << job;
    // The per-side and per-corner buckets of the JSON partition the same sum.
    double buckets[2] = {0, 0};
    for (const auto& itf : r.interfaces)
      for (int k = 0; k < 2; ++k) buckets[k] += itf.extra["out_of_balance"][static_cast<std::size_t>(k)].get<double>();
    for (const auto& c : r.extra["corners"])
      for (int k = 0; k < 2; ++k) buckets[k] += c["out_of_balance"][static_cast<std::size_t>(k)].get<double>();
    for (int k = 0; k < 2; ++k) EXPECT_NEAR(buckets[k], sum[k], 1e-14 + 1e-12 * r.sum_abs_F[static_cast<std::size_t>(k)]) << job;
  }
}

TEST(Plate2dCheck, PdRegionRules) {
  auto errors_of = [](json doc) {
    auto s = parse_spec(doc);
    return s ? std::vector<Error>{} : s.errors();
  };
  auto names = [](const std::vector<Error>& e, const std::string& ptr) {
    for (const auto& x : e) if (x.pointer == ptr) return true;
    return false;
  };
  json ok = plate_spec(3, "0", "0");
  EXPECT_TRUE(errors_of(ok).empty());
  json out = ok; out["pd_region"]["max"][1] = 40;
  EXPECT_TRUE(names(errors_of(out), "/pd_region/max/1"));
  json edge = ok; edge["pd_region"]["min"][0] = 0.5;   // less than delta = 0.75 of CCM on the left
  EXPECT_TRUE(names(errors_of(edge), "/pd_region/min/0"));
  json top = ok; top["pd_region"]["max"][1] = 33.5;    // less than delta of CCM above
  EXPECT_TRUE(names(errors_of(top), "/pd_region/max/1"));
  json thin = ok; thin["pd_region"]["max"][0] = 8.5;   // shorter than delta along x
  EXPECT_TRUE(names(errors_of(thin), "/pd_region/max/0"));
  json flipped = ok; flipped["pd_region"]["min"][1] = 25;
  EXPECT_TRUE(names(errors_of(flipped), "/pd_region/max/1"));
  json sb = ok; sb["pd_model"]["type"] = "state_based";  // contract: plate2d takes both models
  EXPECT_TRUE(errors_of(sb).empty());
  json three = ok; three["pd_region"]["min"] = {8, 14, 0};
  EXPECT_FALSE(errors_of(three).empty());
}

TEST(Plate2dOutput, ContractKeysAndOutOfBalanceCsv) {
  const Spec spec = parse_or_fail(ccmpd::testing::load_json("jobs/plate2d/case_III.json"));
  const Result r = run_or_fail(spec);
  const json doc = to_json(r, spec);
  for (const char* key : {"nodes", "pd_nodes", "sum_F", "sum_abs_F", "e_r", "gamma", "interfaces", "timings", "F_analytical"})
    EXPECT_TRUE(doc.contains(key)) << key;
  EXPECT_EQ(doc["e_r"].size(), 2u);
  EXPECT_TRUE(doc["timings"].contains("assemble_s"));
  EXPECT_TRUE(doc["timings"].contains("total_s"));
  ASSERT_EQ(doc["interfaces"].size(), 4u);
  for (const auto& itf : doc["interfaces"]) {
    EXPECT_TRUE(itf.contains("position"));
    // Outward from the PD square [8, 18] x [14, 24]: the normal points away from its centre (13, 19).
    const double nx = itf["normal"][0], ny = itf["normal"][1], pos = itf["position"];
    EXPECT_GT(nx != 0 ? nx * (pos - 13.0) : ny * (pos - 19.0), 0.0);
  }
  // The CSV lists exactly the nodes with a share, and its shares add up to sum F.
  const std::string csv = ccmpd::cli::out_of_balance_csv(r, 2);
  std::istringstream in(csv);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "node,x,y,kind,B_x,B_y");
  std::size_t rows = 0, expected_rows = 0;
  double sx = 0;
  while (std::getline(in, line)) {
    ++rows;
    std::vector<std::string> f;
    std::stringstream ls(line);
    for (std::string cell; std::getline(ls, cell, ',');) f.push_back(cell);
    ASSERT_EQ(f.size(), 6u);
    sx += std::stod(f[4]);
  }
  for (std::size_t p = 0; p < r.nodes; ++p)
    expected_rows += (r.node_out_of_balance[2 * p] != 0.0 || r.node_out_of_balance[2 * p + 1] != 0.0);
  EXPECT_EQ(rows, expected_rows);
  EXPECT_GT(rows, 100u);
  EXPECT_NEAR(sx, r.sum_F[0], 1e-12);
}

TEST(Plate2dStateBased, PatchTestsForAnyPoissonRatio) {
  // The LPS rows (omega = 1, no gamma) pass the linear patch tests for any nu, m = 3 and 4.
  for (double nu : {1.0 / 3.0, 0.25})
    for (int m = 3; m <= 4; ++m)
      for (const auto& pt : patches) {
        json doc = plate_spec(m, pt.u1, pt.u2);
        doc["pd_model"] = {{"type", "state_based"}};
        doc["material"]["nu"] = nu;
        const Result r = run_or_fail(parse_or_fail(doc));
        EXPECT_FALSE(r.gamma.has_value());
        EXPECT_TRUE(r.warnings.empty());
        double interior = 0, boundary = 0;
        for (std::size_t p = 0; p < r.nodes; ++p) {
          const double f = std::hypot(r.reactions[2 * p], r.reactions[2 * p + 1]);
          double& slot = on_plate_boundary(r, p, 24, 34) ? boundary : interior;
          slot = std::fmax(slot, f);
        }
        if (pt.rigid) {
          EXPECT_LT(std::fmax(interior, boundary), 1e-14) << pt.name << " nu " << nu << " m " << m;
        } else {
          EXPECT_LE(interior, 1e-12 * boundary) << pt.name << " nu " << nu << " m " << m;
          EXPECT_LE(r.e_r[0], 1e-11) << pt.name;
          EXPECT_LE(r.e_r[1], 1e-11) << pt.name;
        }
      }
}

TEST(Plate2dStateBased, CaseIIImbalanceAndMap) {
  json doc = ccmpd::testing::load_json("jobs/plate2d/case_II.json");
  doc["pd_model"] = {{"type", "state_based"}};
  const Result r = run_or_fail(parse_or_fail(doc));
  EXPECT_LT(r.e_r[0], 1e-13);
  EXPECT_GT(r.e_r[1], 1e-5);  // the quadratic field over the straight side is out of balance here too
  double sum[2] = {0, 0};
  for (std::size_t p = 0; p < r.nodes; ++p) {
    sum[0] += r.node_out_of_balance[2 * p];
    sum[1] += r.node_out_of_balance[2 * p + 1];
  }
  for (int k = 0; k < 2; ++k)
    EXPECT_NEAR(sum[k], r.sum_F[static_cast<std::size_t>(k)], 1e-14 + 1e-12 * r.sum_abs_F[static_cast<std::size_t>(k)]);
  EXPECT_FALSE(r.F_analytical.has_value());  // (74)/(77) are the bond-based leading terms
}

TEST(Plate2dResources, MemoryEstimateCoversTheRun) {
  // Table 9's largest case peaks at ~112 MB (docs/benchmarks.md); the estimate must cover it and
  // stay far from the CSR's 2.6 GB; the state-based bond state adds a byte per family member.
  json doc = ccmpd::testing::load_json("jobs/plate2d/case_II_m8_delta_0p1875.json");
  const double bond = plate2d::memory_bytes(parse_or_fail(doc));
  EXPECT_GT(bond, 112e6);
  EXPECT_LT(bond, 300e6);
  doc["pd_model"] = {{"type", "state_based"}};
  const double state = plate2d::memory_bytes(parse_or_fail(doc));
  EXPECT_GT(state - bond, 1487275.0 * 240);
}
