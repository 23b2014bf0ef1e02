// The result file (solver/io/result_file.hpp, docs/result_file.md): round trips of result.h5 for a
// 1D and a 2D run, the readers' errors, the XDMF sidecar, the CSV export against the text that
// `ccmpd run --out` wrote before (ostringstream, 17 digits), and a failed write that leaves nothing.
// The crack run's round trip is in verification/test_three_point_bending.cpp (its coarse run).
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "io/csv_text.hpp"
#include "io/result_file.hpp"
#include "output.hpp"
#include "test_support.hpp"

using namespace ccmpd;
namespace fs = std::filesystem;

namespace {

struct TempDir {
  fs::path path;
  explicit TempDir(const std::string& tag) {
    path = fs::temp_directory_path() / ("ccmpd-result-file-" + tag + "-" + std::to_string(::getpid()));
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() { fs::remove_all(path); }
};

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream buf;
  buf << in.rdbuf();
  return buf.str();
}

std::size_t count_of(const std::string& text, const std::string& what) {
  std::size_t c = 0;
  for (auto pos = text.find(what); pos != std::string::npos; pos = text.find(what, pos + 1)) ++c;
  return c;
}

const Spec& bar_spec() {
  static const Spec s = ccmpd::testing::parse_or_fail(ccmpd::testing::load_json("jobs/bar1d/case_a.json"));
  return s;
}
const Result& bar_result() {
  static const Result r = ccmpd::testing::run_or_fail(bar_spec());
  return r;
}
const Spec& plate_spec() {
  static const Spec s = ccmpd::testing::parse_or_fail(ccmpd::testing::load_json("jobs/plate2d/case_II.json"));
  return s;
}
const Result& plate_result() {
  static const Result r = ccmpd::testing::run_or_fail(plate_spec());
  return r;
}

std::vector<double> as_doubles(const std::vector<int>& v) { return {v.begin(), v.end()}; }

// The reactions.csv of `ccmpd run --out` before issue 15 (cli/output.cpp then): the reference the
// to_chars export must agree with, number for number.
std::string old_reactions_csv(const Result& result, int dim) {
  std::ostringstream out;
  out.precision(17);
  const char* axes[] = {"x", "y", "z"};
  const char* forces[] = {"F_x", "F_y", "F_z"};
  out << "node";
  for (int k = 0; k < dim; ++k) out << ',' << axes[k];
  out << ",kind";
  for (int k = 0; k < dim; ++k) out << ',' << (dim == 1 ? "F" : forces[k]);
  out << '\n';
  const auto d = static_cast<std::size_t>(dim);
  for (std::size_t i = 0; i < result.node_kind.size(); ++i) {
    out << i;
    for (std::size_t k = 0; k < d; ++k) out << ',' << result.coordinates[i * d + k];
    out << ',' << (result.node_kind[i] == 1 ? "PD" : "FEM");
    for (std::size_t k = 0; k < d; ++k) out << ',' << result.reactions[i * d + k];
    out << '\n';
  }
  return out.str();
}

std::vector<std::vector<std::string>> parse_csv(const std::string& text) {
  std::vector<std::vector<std::string>> rows;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    std::vector<std::string> f;
    std::stringstream ls(line);
    for (std::string cell; std::getline(ls, cell, ',');) f.push_back(cell);
    rows.push_back(f);
  }
  return rows;
}

/// Same rows and columns; numeric cells parse (strtod) to the same double, the others are equal.
void expect_same_csv(const std::string& got, const std::string& want) {
  const auto g = parse_csv(got), w = parse_csv(want);
  ASSERT_EQ(g.size(), w.size());
  ASSERT_FALSE(g.empty());
  EXPECT_EQ(g[0], w[0]) << "header";
  std::size_t numbers = 0, shorter = 0;
  for (std::size_t r = 1; r < g.size(); ++r) {
    ASSERT_EQ(g[r].size(), w[r].size()) << "row " << r;
    for (std::size_t c = 0; c < g[r].size(); ++c) {
      if (g[r][c] == "PD" || g[r][c] == "FEM" || w[r][c] == "PD" || w[r][c] == "FEM") {
        EXPECT_EQ(g[r][c], w[r][c]);
        continue;
      }
      char* end = nullptr;
      const double a = std::strtod(g[r][c].c_str(), &end);
      ASSERT_EQ(*end, '\0') << g[r][c];
      const double b = std::strtod(w[r][c].c_str(), nullptr);
      ASSERT_EQ(std::signbit(a), std::signbit(b)) << "row " << r << " col " << c;
      ASSERT_EQ(a, b) << "row " << r << " col " << c << ": " << g[r][c] << " vs " << w[r][c];
      ++numbers;
      shorter += g[r][c].size() <= w[r][c].size() ? 1 : 0;
    }
  }
  EXPECT_EQ(shorter, numbers) << "the shortest round trip is never longer than 17 digits";
}

}  // namespace

TEST(ResultFile, Bar1dRoundTrip) {
  const Result& r = bar_result();
  const std::size_t n = r.node_kind.size();
  ASSERT_GT(n, 10u);
  ASSERT_EQ(r.coordinates.size(), n);
  TempDir dir("bar1d");
  const std::string h5 = (dir.path / "result.h5").string();
  auto ok = io::write_result_file(h5, r, bar_spec());
  ASSERT_TRUE(ok) << format_errors(ok.errors());

  auto idx = io::read_field_index(h5);
  ASSERT_TRUE(idx) << format_errors(idx.errors());
  EXPECT_EQ(idx->format, "ccmpd-result/2");
  EXPECT_EQ(idx->scene, "bar1d");
  EXPECT_EQ(idx->dim, 1);
  EXPECT_EQ(idx->nodes, n);
  EXPECT_EQ(idx->cells, 0u);
  EXPECT_EQ(idx->node_fields, (std::vector<std::string>{"coordinates", "kind", "reactions"}));
  EXPECT_TRUE(idx->steps.empty());

  auto x = io::read_field(h5, "coordinates");
  ASSERT_TRUE(x) << format_errors(x.errors());
  EXPECT_EQ(x->shape, (std::vector<std::size_t>{n}));
  EXPECT_EQ(x->data, r.coordinates);
  auto f = io::read_field(h5, "reactions");
  ASSERT_TRUE(f);
  EXPECT_EQ(f->data, r.reactions);
  auto kind = io::read_field(h5, "kind");
  ASSERT_TRUE(kind);
  EXPECT_EQ(kind->data, as_doubles(r.node_kind));

  // The document: the result and spec as `ccmpd run` prints them, the summary per component.
  auto doc = io::read_result_document(h5);
  ASSERT_TRUE(doc) << format_errors(doc.errors());
  EXPECT_EQ((*doc)["format"], "ccmpd-result/2");
  EXPECT_EQ((*doc)["dim"], 1);
  EXPECT_EQ((*doc)["spec_sha256"], spec_hash(bar_spec()));
  EXPECT_EQ((*doc)["result"]["spec_sha256"], spec_hash(bar_spec()));
  EXPECT_EQ((*doc)["spec"], bar_spec().doc);
  EXPECT_EQ((*doc)["summary"]["e_r"].get<std::vector<double>>(), r.e_r);
  EXPECT_EQ((*doc)["summary"]["nodes"].get<double>(), static_cast<double>(r.nodes));
  EXPECT_EQ((*doc)["code_version"], code_version());
  EXPECT_EQ((*doc)["summary"]["horizon"].get<double>(), r.horizon);
  if (r.F_analytical) {
    EXPECT_EQ((*doc)["summary"]["F_analytical"].get<std::vector<double>>(), *r.F_analytical);
  }
  EXPECT_FALSE(doc->contains("job_id"));

  // XDMF for a scene without cells: one Polyvertex grid, X from /nodes/coordinates, Y = Z = zeros.
  const std::string xdmf = read_text(dir.path / "result.xdmf");
  EXPECT_EQ(count_of(xdmf, "TopologyType=\"Polyvertex\" NumberOfElements=\"" + std::to_string(n) + "\""), 1u);
  EXPECT_EQ(count_of(xdmf, "GeometryType=\"X_Y_Z\""), 1u);
  EXPECT_EQ(count_of(xdmf, "result.h5:/mesh/zeros"), 2u);
  EXPECT_EQ(count_of(xdmf, "result.h5:/nodes/kind"), 1u);
  EXPECT_EQ(count_of(xdmf, "result.h5:/nodes/reactions"), 1u);
  EXPECT_EQ(count_of(xdmf, "out_of_balance"), 0u);
  EXPECT_EQ(count_of(xdmf, "/steps/"), 0u);
  auto zeros = io::read_hdf5_doubles(h5, "/mesh/zeros");
  ASSERT_TRUE(zeros);
  EXPECT_EQ(*zeros, std::vector<double>(n, 0.0));
}

TEST(ResultFile, ReadersNameWhatIsMissing) {
  TempDir dir("errors");
  const std::string h5 = (dir.path / "result.h5").string();
  ASSERT_TRUE(io::write_result_file(h5, bar_result(), bar_spec()));
  auto unknown = io::read_field(h5, "pressure");
  ASSERT_FALSE(unknown);
  EXPECT_EQ(unknown.errors().front().kind, ErrorKind::invalid_spec);
  EXPECT_NE(unknown.errors().front().reason.find("'pressure'"), std::string::npos) << unknown.errors().front().reason;
  auto step = io::read_field(h5, "damage", 7);
  ASSERT_FALSE(step);
  EXPECT_EQ(step.errors().front().kind, ErrorKind::invalid_spec);
  EXPECT_NE(step.errors().front().reason.find("no step 7"), std::string::npos) << step.errors().front().reason;
  auto no_step = io::read_field(h5, "damage");
  ASSERT_FALSE(no_step);
  EXPECT_NE(no_step.errors().front().reason.find("give step"), std::string::npos) << no_step.errors().front().reason;
  auto cells = io::read_field(h5, "cells");
  ASSERT_FALSE(cells);
  EXPECT_EQ(cells.errors().front().kind, ErrorKind::invalid_spec);
  auto hist = io::read_field(h5, "history/e_r.scheme1");
  ASSERT_FALSE(hist);
  EXPECT_NE(hist.errors().front().reason.find("e_r.scheme1"), std::string::npos);
  auto walk = io::read_field(h5, "../nodes/kind");
  ASSERT_FALSE(walk);
  EXPECT_EQ(walk.errors().front().kind, ErrorKind::invalid_spec);
  // Unreadable files are io errors.
  auto missing = io::read_field((dir.path / "none.h5").string(), "kind");
  ASSERT_FALSE(missing);
  EXPECT_EQ(missing.errors().front().kind, ErrorKind::io);
  std::ofstream(dir.path / "text.h5") << "not HDF5\n";
  auto text = io::read_field_index((dir.path / "text.h5").string());
  ASSERT_FALSE(text);
  EXPECT_EQ(text.errors().front().kind, ErrorKind::io);
  EXPECT_FALSE(io::read_result_document((dir.path / "text.h5").string()));
}

TEST(ResultFile, Plate2dRoundTripAndCsvExport) {
  const Result& r = plate_result();
  const std::size_t n = r.node_kind.size();
  ASSERT_EQ(r.coordinates.size(), 2 * n);
  ASSERT_EQ(r.node_out_of_balance.size(), 2 * n);
  TempDir dir("plate2d");
  cli::RealDisk disk;
  auto written = cli::write_outputs(disk, dir.path.string(), r, plate_spec());
  ASSERT_TRUE(written) << format_errors(written.errors());
  // No CSV by default.
  EXPECT_FALSE(fs::exists(dir.path / "reactions.csv"));
  EXPECT_FALSE(fs::exists(dir.path / "out_of_balance.csv"));
  for (const char* f : {"result.json", "spec.resolved.json", "result.h5", "result.xdmf"}) EXPECT_TRUE(fs::exists(dir.path / f)) << f;
  const std::string h5 = (dir.path / "result.h5").string();

  auto idx = io::read_field_index(h5);
  ASSERT_TRUE(idx);
  EXPECT_EQ(idx->dim, 2);
  EXPECT_EQ(idx->scene, "plate2d");
  EXPECT_EQ(idx->nodes, n);
  EXPECT_EQ(idx->node_fields, (std::vector<std::string>{"coordinates", "kind", "out_of_balance", "reactions"}));
  for (const char* name : {"coordinates", "reactions", "out_of_balance"}) {
    auto f = io::read_field(h5, name);
    ASSERT_TRUE(f) << name;
    EXPECT_EQ(f->shape, (std::vector<std::size_t>{n, 2})) << name;
    const auto& want = std::string(name) == "coordinates" ? r.coordinates : std::string(name) == "reactions" ? r.reactions : r.node_out_of_balance;
    EXPECT_EQ(f->data, want) << name;
  }
  // The map's column sums are the result's sum F (docs/plate2d.md): a number read back from the file.
  auto b = io::read_field(h5, "out_of_balance");
  double sy = 0;
  for (std::size_t p = 0; p < n; ++p) sy += b->data[2 * p + 1];
  EXPECT_NEAR(sy, r.sum_F[1], 1e-12 * r.sum_abs_F[1]);
  EXPECT_NEAR(sy, -1.53e-4, 0.005e-4);  // case II, m = 3: docs/plate2d.md

  const std::string xdmf = read_text(dir.path / "result.xdmf");
  EXPECT_EQ(count_of(xdmf, "TopologyType=\"Polyvertex\""), 1u);
  EXPECT_EQ(count_of(xdmf, "GeometryType=\"XY\""), 1u);
  EXPECT_EQ(count_of(xdmf, "Dimensions=\"" + std::to_string(n) + " 2\""), 3u);  // coordinates, reactions, out_of_balance
  for (const char* ds : {"/nodes/coordinates", "/nodes/kind", "/nodes/reactions", "/nodes/out_of_balance"})
    EXPECT_EQ(count_of(xdmf, std::string("result.h5:") + ds + "<"), 1u) << ds;

  // Export: the same numbers as the old ostringstream text, in fewer bytes.
  TempDir out("plate2d-csv");
  auto files = io::export_csv(h5, out.path.string());
  ASSERT_TRUE(files) << format_errors(files.errors());
  ASSERT_EQ(files->size(), 2u);
  const std::string csv = read_text(out.path / "reactions.csv");
  expect_same_csv(csv, old_reactions_csv(r, 2));
  EXPECT_EQ(csv, cli::reactions_csv(r, 2));
  EXPECT_EQ(read_text(out.path / "out_of_balance.csv"), cli::out_of_balance_csv(r, 2));
  EXPECT_LT(csv.size(), old_reactions_csv(r, 2).size());
  // --csv on run writes the same two files.
  TempDir both("plate2d-run-csv");
  ASSERT_TRUE(cli::write_outputs(disk, both.path.string(), r, plate_spec(), cli::OutputOptions{true}));
  EXPECT_EQ(read_text(both.path / "reactions.csv"), csv);
  EXPECT_EQ(read_text(both.path / "out_of_balance.csv"), read_text(out.path / "out_of_balance.csv"));
}

TEST(ResultFile, CsvNumbersRoundTrip) {
  // Values where 17 significant digits and the shortest form differ, and the edge cases.
  Result r;
  r.node_kind = {0, 1, 0, 1};
  r.coordinates = {0.1, 1.0 / 3.0, -0.0, 1e-300, 5e-324, 1.7976931348623157e308, 123456789.125, -2.5e-5};
  r.reactions = {1e21, -1e-7, 0.30000000000000004, 2.0, -1.0 / 7.0, 6.02214076e23, 0.0, 4.9406564584124654e-324};
  expect_same_csv(cli::reactions_csv(r, 2), old_reactions_csv(r, 2));
  expect_same_csv(cli::reactions_csv(r, 1), old_reactions_csv(r, 1));
  EXPECT_EQ(cli::reactions_csv(r, 1).substr(0, 13), "node,x,kind,F");
  EXPECT_NE(cli::reactions_csv(r, 2).find("\n0,0.1,0.3333333333333333,FEM,1e+21,-1e-07\n"), std::string::npos) << cli::reactions_csv(r, 2);
}

TEST(ResultFile, SchemeTwoTypingOnlyWhereItRan) {
  // A hand-built 2D crack result: two snapshots, scheme 2 typing at the second only.
  Result r;
  r.scene = "three_point_bending";
  r.node_kind = {0, 0, 1, 1, 0, 1};
  r.coordinates = {0, 0, 1, 0, 2, 0, 0, 1, 1, 1, 2, 1};
  r.reactions.assign(12, 0.5);
  r.cells = {0, 1, 4, 3, 1, 2, 5, 4};
  for (int step : {10, 20}) {
    FieldSnapshot s;
    s.step = step;
    s.load = 0.1 * step;
    s.displacement.assign(12, 0.01 * step);
    s.damage = {0, 0, 0.5, 0.25, 0, 1};
    s.d2 = {1, 2, 3, 4, 5, 6};
    s.node_kind = r.node_kind;
    if (step == 20) s.node_kind_scheme2 = {0, 1, 1, 1, 1, 1};
    r.snapshots.push_back(s);
  }
  r.history = nlohmann::json::array({{{"step", 10}, {"e_r", {{"scheme1", 0.25}}}, {"target_met", true}},
                                     {{"step", 20}, {"e_r", {{"scheme1", 0.5}, {"scheme2", 0.125}}}, {"crack_tip", {1.5, 2.5}}}});
  TempDir dir("scheme2");
  const std::string h5 = (dir.path / "result.h5").string();
  ASSERT_TRUE(io::write_result_file(h5, r, plate_spec()));
  auto idx = io::read_field_index(h5);
  ASSERT_TRUE(idx);
  EXPECT_EQ(idx->cells, 2u);
  ASSERT_EQ(idx->steps.size(), 2u);
  EXPECT_EQ(idx->steps[0].step, 10);
  EXPECT_DOUBLE_EQ(idx->steps[1].load, 2.0);
  EXPECT_EQ(idx->steps[0].fields, (std::vector<std::string>{"D2", "damage", "displacement", "node_type"}));
  EXPECT_EQ(idx->steps[1].fields, (std::vector<std::string>{"D2", "damage", "displacement", "node_type", "node_type_scheme2"}));
  EXPECT_EQ(idx->history_fields, (std::vector<std::string>{"crack_tip", "e_r.scheme1", "e_r.scheme2", "step", "target_met"}));
  auto k2 = io::read_field(h5, "node_type_scheme2", 20);
  ASSERT_TRUE(k2);
  EXPECT_EQ(k2->data, as_doubles(r.snapshots[1].node_kind_scheme2));
  auto none = io::read_field(h5, "node_type_scheme2", 10);
  ASSERT_FALSE(none);
  EXPECT_NE(none.errors().front().reason.find("'node_type_scheme2' at step 10"), std::string::npos);
  auto e2 = io::read_field(h5, "history/e_r.scheme2");
  ASSERT_TRUE(e2);
  ASSERT_EQ(e2->data.size(), 2u);
  EXPECT_TRUE(std::isnan(e2->data[0])) << "a step without the key holds NaN";
  EXPECT_EQ(e2->data[1], 0.125);
  auto tip = io::read_field(h5, "history/crack_tip");
  ASSERT_TRUE(tip);
  EXPECT_EQ(tip->shape, (std::vector<std::size_t>{2, 2}));
  EXPECT_EQ(tip->data[3], 2.5);
  auto met = io::read_field(h5, "history/target_met");
  ASSERT_TRUE(met);
  EXPECT_EQ(met->data[0], 1.0);
  auto u = io::read_field(h5, "displacement", 20);
  ASSERT_TRUE(u);
  EXPECT_EQ(u->shape, (std::vector<std::size_t>{6, 3}));
  EXPECT_EQ(u->data[3 * 5 + 1], 0.2);
  EXPECT_EQ(u->data[3 * 5 + 2], 0.0);
  auto cells = io::read_field(h5, "cells");
  ASSERT_TRUE(cells);
  EXPECT_EQ(cells->shape, (std::vector<std::size_t>{2, 4}));
  // The XDMF names node_type_scheme2 at step 20 only, and every dataset it names exists.
  const std::string x = io::result_xdmf(r, plate_spec(), "result.h5");
  EXPECT_EQ(count_of(x, "result.h5:/steps/000020/node_type_scheme2<"), 1u);
  EXPECT_EQ(count_of(x, "/steps/000010/node_type_scheme2"), 0u);
  EXPECT_EQ(count_of(x, "CollectionType=\"Temporal\""), 1u);
  EXPECT_EQ(count_of(x, "TopologyType=\"Quadrilateral\" NumberOfElements=\"2\""), 2u);
  for (auto pos = x.find("result.h5:"); pos != std::string::npos; pos = x.find("result.h5:", pos + 1)) {
    const auto end = x.find('<', pos);
    const std::string ds = x.substr(pos + 10, end - pos - 10);
    EXPECT_TRUE(io::read_hdf5_doubles(h5, ds)) << "the XDMF names " << ds << ", which the file lacks";
  }
  EXPECT_EQ(read_text(dir.path / "result.xdmf"), x);
}

TEST(ResultFile, AttemptAttributesAreAdded) {
  TempDir dir("attempt");
  const std::string h5 = (dir.path / "result.h5").string();
  ASSERT_TRUE(io::write_result_file(h5, bar_result(), bar_spec()));
  io::AttemptAttributes a;
  a.job_id = 42;
  a.attempt = 2;
  a.wall_s = 1.5;
  a.cpu_s = 2.25;
  a.max_rss_kb = 123456;
  ASSERT_TRUE(io::add_attempt_attributes(h5, a));
  a.attempt = 3;  // again: attributes are replaced, not duplicated
  ASSERT_TRUE(io::add_attempt_attributes(h5, a));
  auto doc = io::read_result_document(h5);
  ASSERT_TRUE(doc);
  EXPECT_EQ((*doc)["job_id"], 42);
  EXPECT_EQ((*doc)["attempt"], 3);
  EXPECT_EQ((*doc)["summary"]["wall_s"], 1.5);
  EXPECT_EQ((*doc)["summary"]["cpu_s"], 2.25);
  EXPECT_EQ((*doc)["summary"]["max_rss_kb"], 123456.0);
  EXPECT_FALSE(io::add_attempt_attributes((dir.path / "none.h5").string(), a));
}

TEST(ResultFile, FailedWriteLeavesNothingBehind) {
  TempDir dir("failed");
  // A directory that cannot hold files: its "parent" is a regular file (ENOTDIR, also as root).
  std::ofstream(dir.path / "plain") << "x";
  const std::string h5 = (dir.path / "plain" / "result.h5").string();
  auto ok = io::write_result_file(h5, bar_result(), bar_spec());
  ASSERT_FALSE(ok);
  EXPECT_EQ(ok.errors().front().kind, ErrorKind::io);
  EXPECT_NE(ok.errors().front().reason.find("result.h5"), std::string::npos) << ok.errors().front().reason;
  std::size_t entries = 0;
  for (const auto& e : fs::directory_iterator(dir.path)) entries += e.path().filename() == "plain" ? 0 : 1;
  EXPECT_EQ(entries, 0u);
  // A read-only directory (only where permissions bind: not as root).
  if (::geteuid() != 0) {
    const fs::path ro = dir.path / "ro";
    fs::create_directories(ro);
    fs::permissions(ro, fs::perms::owner_read | fs::perms::owner_exec);
    auto denied = io::write_result_file((ro / "result.h5").string(), bar_result(), bar_spec());
    EXPECT_FALSE(denied);
    EXPECT_TRUE(fs::is_empty(ro));
    fs::permissions(ro, fs::perms::owner_all);
  }
  // A write that fails half way (the dataset cannot be created twice is not reachable from outside;
  // an XDMF sidecar that cannot be committed is): a directory in the sidecar's place.
  fs::create_directories(dir.path / "busy" / "result.xdmf");
  auto sidecar = io::write_result_file((dir.path / "busy" / "result.h5").string(), bar_result(), bar_spec());
  ASSERT_FALSE(sidecar);
  for (const auto& e : fs::directory_iterator(dir.path / "busy"))
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << "temporary left behind: " << e.path();
}

TEST(ResultFile, DeflatedChunksReadBackAcrossChunkBoundaries) {
  // 150,001 nodes: three chunks of 65,536 rows, the last one partial (the writer deflates chunks
  // itself and stores them with H5Dwrite_chunk; HDF5's filters must read them back bit for bit).
  const std::size_t n = 150001;
  Result r;
  r.scene = "plate2d";
  r.node_kind.resize(n);
  r.coordinates.resize(2 * n);
  r.reactions.resize(2 * n);
  r.node_out_of_balance.assign(2 * n, 0.0);
  FieldSnapshot s;
  s.step = 3;
  s.displacement.resize(2 * n);
  s.damage.resize(n);
  s.d2.resize(n);
  for (std::size_t p = 0; p < n; ++p) {
    r.node_kind[p] = (p * 7919) % 5 == 0 ? 1 : 0;
    r.coordinates[2 * p] = 0.0234375 * static_cast<double>(p % 1025);
    r.coordinates[2 * p + 1] = 0.0234375 * static_cast<double>(p / 1025);
    r.reactions[2 * p] = std::sin(0.001 * static_cast<double>(p));
    r.reactions[2 * p + 1] = -1.0 / (1.0 + static_cast<double>(p));
    s.displacement[2 * p] = std::cos(static_cast<double>(p));
    s.displacement[2 * p + 1] = 1e-300 * static_cast<double>(p);
    s.damage[p] = p % 3 == 0 ? 0.5 : 0.0;
    s.d2[p] = std::exp(-1e-4 * static_cast<double>(p));
  }
  r.node_out_of_balance[2 * (n - 1) + 1] = 2.5;
  s.node_kind = r.node_kind;
  s.node_kind_scheme2.assign(n, 1);
  r.snapshots.push_back(s);
  TempDir dir("chunks");
  const std::string h5 = (dir.path / "result.h5").string();
  ASSERT_TRUE(io::write_result_file(h5, r, plate_spec()));
  auto eq = [&](const std::string& name, std::optional<int> step, const std::vector<double>& want) {
    auto f = io::read_field(h5, name, step);
    ASSERT_TRUE(f) << name;
    ASSERT_EQ(f->data.size(), want.size()) << name;
    for (std::size_t k = 0; k < want.size(); ++k) ASSERT_EQ(f->data[k], want[k]) << name << " [" << k << "]";
  };
  eq("coordinates", std::nullopt, r.coordinates);
  eq("reactions", std::nullopt, r.reactions);
  eq("out_of_balance", std::nullopt, r.node_out_of_balance);
  eq("kind", std::nullopt, as_doubles(r.node_kind));
  std::vector<double> u3(3 * n, 0.0);
  for (std::size_t p = 0; p < n; ++p) {
    u3[3 * p] = s.displacement[2 * p];
    u3[3 * p + 1] = s.displacement[2 * p + 1];
  }
  eq("displacement", 3, u3);
  eq("damage", 3, s.damage);
  eq("D2", 3, s.d2);
  eq("node_type_scheme2", 3, std::vector<double>(n, 1.0));
  // And the same file without compression holds the same numbers.
  const std::string plain = (dir.path / "plain.h5").string();
  ASSERT_TRUE(io::write_result_file(plain, r, plate_spec(), io::WriteOptions{0, 0}));
  EXPECT_GT(fs::file_size(plain), fs::file_size(h5));
  auto a = io::read_field(plain, "reactions"), b = io::read_field(h5, "reactions");
  ASSERT_TRUE(a && b);
  EXPECT_EQ(a->data, b->data);
}
