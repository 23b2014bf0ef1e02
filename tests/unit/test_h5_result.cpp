// HDF5 result files: written atomically, and read back with what was stored.
#include <gtest/gtest.h>

#include <filesystem>

#include "store/h5_result.hpp"
#include "service/test_support.hpp"

using namespace ccmpd::server;
using ccmpd::test::TempDir;
using nlohmann::json;

TEST(Hdf5Result, RoundTrip) {
  TempDir dir;
  Hdf5ResultWriter writer(dir / "results");
  ResultFile f;
  f.job_id = 7;
  f.attempt = 2;
  f.spec = {{"scene", "bar1d"}, {"grid", {{"dx", 1.0}, {"length", 30.0}}}};
  f.spec_hash = "deadbeef";
  f.code_version = "0.1.0+test";
  f.result = {{"e_r", {5.78e-4}}, {"sum_F", {-2.3e-7}}};
  f.summary = {{"e_r", {5.78e-4}}, {"sum_F", {-2.3e-7}}, {"sum_abs_F", {3.99e-4}}, {"F_analytical", {-2.6e-7}},
               {"nodes", 3}, {"horizon", 3.0}, {"m", 3.0}, {"dx", 1.0}};
  f.stats.wall_s = 0.25;
  f.stats.cpu_s = 0.125;
  f.dim = 1;
  f.coordinates = {0, 1, 2};
  f.reactions = {1e-4, 0, -1e-4};
  f.kind = {0, 1, 0};
  f.history = json::array({{{"step", 0}, {"load", 0.5}, {"e_r", {{"fem", 0.1}, {"pd", 0.2}}}, {"note", "a"}},
                           {{"step", 1}, {"load", 1.0}, {"e_r", {{"fem", 0.3}, {"pd", 0.4}}}, {"note", "b"}}});
  auto path = writer.write(f);
  ASSERT_TRUE(path.ok()) << ccmpd::format_errors(path.errors());
  EXPECT_EQ(*path, dir / "results/j7.a2.h5");
  for (const auto& e : std::filesystem::directory_iterator(dir / "results"))
    EXPECT_EQ(e.path().extension(), ".h5") << "no temporary file may remain: " << e.path();
  auto back = read_result_file(*path);
  ASSERT_TRUE(back.ok());
  const json& b = *back;
  EXPECT_EQ(b["format"], "ccmpd-result/1");
  EXPECT_EQ(b["spec_sha256"], "deadbeef");
  EXPECT_EQ(b["code_version"], "0.1.0+test");
  EXPECT_EQ(b["spec"], f.spec);
  EXPECT_EQ(b["result"], f.result);
  EXPECT_EQ(b["summary"]["e_r"]["data"][0], 5.78e-4);
  EXPECT_EQ(b["summary"]["F_analytical"]["data"][0], -2.6e-7);
  EXPECT_EQ(b["summary"]["horizon"], 3.0);
  EXPECT_EQ(b["summary"]["wall_s"], 0.25);
  EXPECT_EQ(b["nodes"]["reactions"]["data"], json::array({1e-4, 0, -1e-4}));
  EXPECT_EQ(b["nodes"]["coordinates"]["shape"], json::array({3}));
  EXPECT_EQ(b["history"], f.history);
  // Numeric history keys become datasets (nested keys joined by '.'); strings stay in the JSON.
  EXPECT_EQ(b["history_datasets"], json::array({"e_r.fem", "e_r.pd", "json", "load", "step"}));
}

TEST(Hdf5Result, TwoDimensionalNodes) {
  TempDir dir;
  Hdf5ResultWriter writer(dir.path());
  ResultFile f;
  f.job_id = 1;
  f.attempt = 1;
  f.spec = {{"scene", "plate2d"}};
  f.dim = 2;
  f.coordinates = {0, 0, 1, 0};
  f.reactions = {1, 2, 3, 4};
  f.kind = {1, 1};
  auto path = writer.write(f);
  ASSERT_TRUE(path.ok());
  auto back = read_result_file(*path);
  ASSERT_TRUE(back.ok());
  EXPECT_EQ((*back)["nodes"]["reactions"]["shape"], json::array({2, 2}));
  EXPECT_EQ((*back)["nodes"]["reactions"]["data"], json::array({1, 2, 3, 4}));
  EXPECT_FALSE(back->contains("history"));
}

TEST(Hdf5Result, UnwritableDirectoryIsAnError) {
  Hdf5ResultWriter writer("/proc/ccmpd-cannot-exist");
  ResultFile f;
  f.spec = {{"scene", "bar1d"}};
  EXPECT_FALSE(writer.write(f).ok());
}
