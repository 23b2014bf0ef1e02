// Result files: the engine's result.h5 adopted by the service (attributes added, moved with its
// XDMF sidecar under the stored name), and read back in both formats: "ccmpd-result/2" and the
// "ccmpd-result/1" files old data directories hold (tests/service/data/ccmpd-result-1.h5, written
// by the service's former encoder).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "io/result_file.hpp"
#include "service/result_fixture.hpp"
#include "service/test_support.hpp"
#include "store/h5_result.hpp"

using namespace ccmpd::server;
using ccmpd::test::TempDir;
using nlohmann::json;

namespace {

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace

TEST(Hdf5Result, ReadsTheOldFormatOfExistingDataDirectories) {
  auto back = read_result_file(ccmpd::test::source_path("tests/service/data/ccmpd-result-1.h5"));
  ASSERT_TRUE(back.ok()) << ccmpd::format_errors(back.errors());
  const json& b = *back;
  EXPECT_EQ(b["format"], "ccmpd-result/1");
  EXPECT_EQ(b["scene"], "plate2d");
  EXPECT_EQ(b["job_id"], 7);
  EXPECT_EQ(b["attempt"], 2);
  EXPECT_EQ(b["spec_sha256"], "deadbeef");
  EXPECT_EQ(b["code_version"], "0.1.0+v1-fixture");
  EXPECT_EQ(b["spec"]["grid"]["size"], json::array({2.0, 1.0}));
  EXPECT_EQ(b["result"]["e_r"][1], 1.25e-3);
  EXPECT_EQ(b["summary"]["e_r"]["data"], json::array({5.78e-4, 1.25e-3}));
  EXPECT_EQ(b["summary"]["wall_s"], 0.25);
  EXPECT_EQ(b["summary"]["max_rss_kb"], 4096);
  EXPECT_EQ(b["nodes"]["reactions"]["shape"], json::array({3, 2}));
  EXPECT_EQ(b["nodes"]["reactions"]["data"], json::array({1e-4, 2e-4, 0, 0, -1e-4, -2e-4}));
  EXPECT_EQ(b["nodes"]["out_of_balance"]["data"][2], 0.5);
  EXPECT_EQ(b["history"][1]["e_r"]["pd"], 0.4);
  EXPECT_EQ(b["history_datasets"], json::array({"e_r.fem", "e_r.pd", "json", "load", "step"}));
  EXPECT_FALSE(b.contains("steps"));
}

TEST(Hdf5Result, AFileOfAnotherKindIsRefused) {
  TempDir dir;
  { std::ofstream(dir / "x.h5") << "not hdf5"; }
  EXPECT_FALSE(read_result_file(dir / "x.h5").ok());
  EXPECT_FALSE(read_result_file(dir / "missing.h5").ok());
}

TEST(Hdf5Result, TheSidecarIsRetargetedToTheStoredName) {
  const std::string x =
      "<DataItem Format=\"HDF\" Dimensions=\"4 2\">result.h5:/nodes/coordinates</DataItem>\n"
      "<DataItem Format=\"HDF\" Dimensions=\"4\">\n  /tmp/w/out/result.h5:/steps/000010/damage\n</DataItem>\n"
      "<Attribute Name=\"result.h5 is not a reference\"/>\n";
  const std::string y = retarget_xdmf(x, "j3.a1.h5");
  EXPECT_EQ(y,
            "<DataItem Format=\"HDF\" Dimensions=\"4 2\">j3.a1.h5:/nodes/coordinates</DataItem>\n"
            "<DataItem Format=\"HDF\" Dimensions=\"4\">\n  j3.a1.h5:/steps/000010/damage\n</DataItem>\n"
            "<Attribute Name=\"result.h5 is not a reference\"/>\n");
  EXPECT_EQ(xdmf_path_of("/d/results/j3.a1.h5"), "/d/results/j3.a1.xdmf");
  EXPECT_EQ(result_file_name(12, 3), "j12.a3.h5");
}

TEST(Hdf5Result, AdoptionAddsTheAttemptAndMovesTheFileWithItsSidecar) {
  TempDir dir;
  std::filesystem::create_directories(dir / "out");
  ccmpd::test::write_crack_result_file(dir / "out/result.h5");
  ASSERT_TRUE(std::filesystem::exists(dir / "out/result.xdmf"));
  Hdf5ResultWriter writer(dir / "results");
  AdoptRequest r;
  r.source = dir / "out/result.h5";
  r.job_id = 3;
  r.attempt = 2;
  r.stats.wall_s = 1.5;
  r.stats.cpu_s = 1.25;
  r.stats.max_rss_kb = 12345;
  auto path = writer.adopt(r);
  ASSERT_TRUE(path.ok()) << ccmpd::format_errors(path.errors());
  EXPECT_EQ(*path, dir / "results/j3.a2.h5");
  EXPECT_FALSE(std::filesystem::exists(dir / "out/result.h5"));
  EXPECT_FALSE(std::filesystem::exists(dir / "out/result.xdmf"));
  for (const auto& e : std::filesystem::directory_iterator(dir / "results"))
    EXPECT_TRUE(e.path().extension() == ".h5" || e.path().extension() == ".xdmf") << "no temporary file may remain: " << e.path();

  auto back = read_result_file(*path);
  ASSERT_TRUE(back.ok()) << ccmpd::format_errors(back.errors());
  EXPECT_EQ((*back)["format"], "ccmpd-result/2");
  EXPECT_EQ((*back)["job_id"], 3);
  EXPECT_EQ((*back)["attempt"], 2);
  EXPECT_EQ((*back)["summary"]["wall_s"], 1.5);
  EXPECT_EQ((*back)["summary"]["cpu_s"], 1.25);
  EXPECT_EQ((*back)["summary"]["max_rss_kb"], 12345);
  EXPECT_EQ((*back)["steps"], json::array({0, 2}));
  EXPECT_EQ((*back)["nodes"]["coordinates"]["shape"], json::array({6, 2}));
  // The snapshot fields are there as the engine wrote them.
  auto damage = ccmpd::io::read_field(*path, "damage", 2);
  ASSERT_TRUE(damage.ok()) << ccmpd::format_errors(damage.errors());
  EXPECT_EQ(damage->data, (std::vector<double>{0, 0.1, 0.2, 0.3, 0.4, 0.5}));

  // Every HDF5 reference of the stored sidecar names the stored file and an existing dataset.
  const std::string xdmf = slurp(dir / "results/j3.a2.xdmf");
  EXPECT_EQ(xdmf.find("result.h5"), std::string::npos) << xdmf;
  int refs = 0;
  for (std::size_t p = xdmf.find("j3.a2.h5:/"); p != std::string::npos; p = xdmf.find("j3.a2.h5:/", p + 1)) {
    const std::size_t b = p + std::string("j3.a2.h5:").size();
    const std::string dataset = xdmf.substr(b, xdmf.find('<', b) - b);
    std::vector<std::size_t> shape;
    EXPECT_TRUE(ccmpd::io::read_hdf5_doubles(*path, dataset, &shape).ok()) << dataset;
    ++refs;
  }
  EXPECT_GE(refs, 2 * 5);  // two steps, each with the mesh and its fields

  writer.discard(*path);
  EXPECT_FALSE(std::filesystem::exists(dir / "results/j3.a2.h5"));
  EXPECT_FALSE(std::filesystem::exists(dir / "results/j3.a2.xdmf"));
}

TEST(Hdf5Result, AnAttemptWithoutAFileIsAnIoError) {
  TempDir dir;
  Hdf5ResultWriter writer(dir / "results");
  AdoptRequest r;
  r.source = dir / "out/result.h5";
  r.job_id = 1;
  r.attempt = 1;
  auto path = writer.adopt(r);
  ASSERT_FALSE(path.ok());
  EXPECT_EQ(path.errors().front().kind, ccmpd::ErrorKind::io);
  EXPECT_NE(path.errors().front().reason.find("result.h5"), std::string::npos);
}
