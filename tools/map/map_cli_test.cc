#include "tools/map/map_cli.h"

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "emloc/core/map_io.h"
#include "emloc/core/synthetic_map.h"
#include "emloc/matcher/feature_cache.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {
namespace fs = std::filesystem;

struct Result {
  int code;
  std::string out;
  std::string err;
};

Result RunCli(std::vector<std::string> args) {
  args.insert(args.begin(), "emloc_map");
  std::vector<const char*> argv;
  for (const std::string& a : args) argv.push_back(a.c_str());
  std::ostringstream out, err;
  const int code = RunMapCli(static_cast<int>(argv.size()), argv.data(), out, err);
  return {code, out.str(), err.str()};
}

// The number after "key": in a flat JSON object.
std::string JsonValue(const std::string& json, const std::string& key) {
  const std::string needle = "\"" + key + "\":";
  const size_t start = json.find(needle);
  if (start == std::string::npos) return "<missing>";
  const size_t begin = start + needle.size();
  const size_t end = json.find_first_of(",}", begin);
  return json.substr(begin, end - begin);
}

size_t Lines(const std::string& text) { return std::count(text.begin(), text.end(), '\n'); }

TEST(MapCli, InfoJsonReportsTheMapNumbers) {
  testing::TempDir dir;
  core::SyntheticMapOptions options;
  options.num_nodes = 8;
  options.num_points = 900;
  const core::Map map = core::MakeSyntheticMap(options);
  const fs::path path = dir.path() / "map.emloc";
  std::string error;
  ASSERT_TRUE(core::WriteMap(map, path, &error)) << error;

  const Result r = RunCli({"info", path.string(), "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Lines(r.out), 1u);
  EXPECT_EQ(r.out.front(), '{');
  EXPECT_EQ(JsonValue(r.out, "nodes"), "8");
  EXPECT_EQ(JsonValue(r.out, "points"), "900");
  EXPECT_EQ(JsonValue(r.out, "edges"), "7");
  EXPECT_EQ(JsonValue(r.out, "traces"), "2");
  EXPECT_EQ(JsonValue(r.out, "models"), "1");
  EXPECT_EQ(JsonValue(r.out, "bytes"), std::to_string(fs::file_size(path)));
  EXPECT_EQ(JsonValue(r.out, "scale_source"), "\"ground_truth\"");
  EXPECT_EQ(JsonValue(r.out, "units"), "\"m\"");
  const double mean = core::Summarize(map).mean_visible_points_per_node;
  EXPECT_NEAR(std::stod(JsonValue(r.out, "mean_visible_points_per_node")), mean, 1e-3 * mean);
  EXPECT_GT(mean, 10.0);
  EXPECT_TRUE(r.err.empty());
}

TEST(MapCli, InfoTextAndVerify) {
  testing::TempDir dir;
  const fs::path path = dir.path() / "map.emloc";
  core::SyntheticMapOptions options;
  options.num_nodes = 5;
  options.num_points = 300;
  std::string error;
  ASSERT_TRUE(core::WriteSyntheticMap(options, path, &error)) << error;
  Result r = RunCli({"info", path.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("nodes:                        5\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("points:                       300\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("scale source:                 ground_truth"), std::string::npos);
  EXPECT_NE(r.out.find("format version:               " + std::to_string(core::kMapFormatVersion) + "\n"), std::string::npos);
  EXPECT_NE(r.out.find("dropped cameras:              0\n"), std::string::npos) << r.out;
  r = RunCli({"verify", path.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out.rfind("ok: ", 0), 0u) << r.out;
}

TEST(MapCli, InfoListsTheDroppedCameras) {
  testing::TempDir dir;
  core::SyntheticMapOptions options;
  options.num_nodes = 6;
  options.num_points = 200;
  core::Map map = core::MakeSyntheticMap(options);
  map.metadata.provenance.dropped_cameras = {
      {"walk/frame00056.jpg", "chain jump: 1.72 and 1.69 from frame00055.jpg and frame00057.jpg"},
      {"walk/frame00090.jpg", "too few observations: 9 registered 3D points observed (minimum 15)"}};
  const fs::path path = dir.path() / "map.emloc";
  std::string error;
  ASSERT_TRUE(core::WriteMap(map, path, &error)) << error;
  Result r = RunCli({"info", path.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("dropped cameras:              2\n"
                       "  walk/frame00056.jpg: chain jump: 1.72 and 1.69 from frame00055.jpg and "
                       "frame00057.jpg\n"
                       "  walk/frame00090.jpg: too few observations: 9 registered 3D points observed "
                       "(minimum 15)\n"),
            std::string::npos)
      << r.out;
  r = RunCli({"info", path.string(), "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("\"dropped_cameras\":[{\"image\":\"walk/frame00056.jpg\",\"reason\":\"chain "
                       "jump: 1.72"),
            std::string::npos)
      << r.out;
}

TEST(MapCli, InfoReadsTheBundledVersion1Map) {
  const fs::path path = testing::SourceDir() / "data/sample/corridor_floor1/corridor_map.emloc";
  const Result r = RunCli({"info", path.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("format version:               1\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("nodes:                        250\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("dropped cameras:              0\n"), std::string::npos) << r.out;
}

TEST(MapCli, SynthWritesAReadableSyntheticMap) {
  testing::TempDir dir;
  const fs::path path = dir.path() / "synth.emloc";
  const Result r =
      RunCli({"synth", "--nodes", "6", "--points", "1234", "--seed", "7", path.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("synthetic"), std::string::npos);
  std::string error;
  const std::optional<core::Map> map = core::ReadMap(path, &error);
  ASSERT_TRUE(map.has_value()) << error;
  EXPECT_EQ(map->nodes.size(), 6u);
  EXPECT_EQ(map->points.size(), 1234u);
  core::SyntheticMapOptions options;
  options.num_nodes = 6;
  options.num_points = 1234;
  options.seed = 7;
  EXPECT_TRUE(*map == core::MakeSyntheticMap(options));
}

TEST(MapCli, CorruptFileGivesExitOneAndOneLine) {
  testing::TempDir dir;
  const fs::path path = dir.path() / "map.emloc";
  core::SyntheticMapOptions options;
  options.num_nodes = 4;
  options.num_points = 200;
  std::string error;
  ASSERT_TRUE(core::WriteSyntheticMap(options, path, &error)) << error;
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  // Damage the index (just before the 32-byte footer): info reads it at open.
  bytes[bytes.size() - 40] ^= 0x01;
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out << bytes;
  }
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"info", path.string()},
        std::vector<std::string>{"info", path.string(), "--json"},
        std::vector<std::string>{"verify", path.string()}}) {
    const Result r = RunCli(args);
    EXPECT_EQ(r.code, 1);
    EXPECT_EQ(Lines(r.err), 1u) << r.err;
    EXPECT_EQ(r.err.rfind("emloc_map: error: ", 0), 0u) << r.err;
    EXPECT_NE(r.err.find("CRC mismatch"), std::string::npos) << r.err;
    EXPECT_TRUE(r.out.empty()) << r.out;
  }
  const Result missing = RunCli({"info", (dir.path() / "nope.emloc").string()});
  EXPECT_EQ(missing.code, 1);
  EXPECT_EQ(Lines(missing.err), 1u);
  EXPECT_NE(missing.err.find("cannot open"), std::string::npos) << missing.err;
}

// `features`: the cache holds every readable image's features, keyed by its bytes; a broken image
// is named and skipped; a folder without images is a runtime error.
TEST(MapCli, FeaturesWritesACacheOfTheImages) {
  testing::TempDir tmp;
  const fs::path images = tmp.path() / "images";
  fs::create_directories(images);
  const fs::path sample = testing::SourceDir() / "data/sample/corridor_floor1";
  for (const char* name : {"frame00001.jpg", "frame00002.jpg"}) fs::copy_file(sample / name, images / name);
  std::ofstream(images / "broken.jpg") << "\xFF\xD8\xFF\x12garbage";
  const fs::path out = tmp.path() / "features.emfeat";
  const Result r = RunCli({"features", "--images", images.string(), "--out", out.string(), "--max-features", "200"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("features of 2 images"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("1 skipped"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("broken.jpg: skipped: "), std::string::npos) << r.err;
  std::string error;
  const auto cache = matcher::FeatureCache::Read(out, &error);
  ASSERT_TRUE(cache) << error;
  EXPECT_EQ(cache->size(), 2u);
  EXPECT_EQ(cache->options().max_num_features, 200);
  std::ifstream in(images / "frame00002.jpg", std::ios::binary);
  const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const matcher::QueryFeatures* f = cache->Find(bytes);
  ASSERT_NE(f, nullptr);
  EXPECT_EQ(f->keypoints.size(), 200u);

  fs::create_directories(tmp.path() / "empty");
  const Result none = RunCli({"features", "--images", (tmp.path() / "empty").string(), "--out", out.string()});
  EXPECT_EQ(none.code, 1);
  EXPECT_NE(none.err.find("no .jpg, .jpeg or .png image in"), std::string::npos) << none.err;
  EXPECT_EQ(RunCli({"features", "--images", (tmp.path() / "absent").string(), "--out", out.string()}).code, 2);
}

// radio: the bundled floor's eight mapping walks as a map of kind radio; a folder without walks
// is a one-line runtime error, a missing one a usage error; the file is written only on success.
TEST(MapCli, RadioWritesTheRadioMapOfAFloor) {
  testing::TempDir tmp;
  const fs::path out = tmp.path() / "site1_F3_map.emloc";
  const fs::path floor = testing::SourceDir() / "data/sample/ilc/site1_F3_map";
  Result r = RunCli({"radio", "--floor", floor.string(), "--out", out.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("radio map of 8 mapping walks"), std::string::npos) << r.out;
  std::string error;
  const auto map = core::ReadMap(out, &error);
  ASSERT_TRUE(map) << error;
  EXPECT_EQ(map->metadata.kind, core::MapKind::kRadio);
  EXPECT_TRUE(map->metadata.fingerprint_settings.has_value());
  EXPECT_TRUE(map->points.empty());
  EXPECT_GT(map->nodes.size(), 50u);
  EXPECT_EQ(map->metadata.provenance.command.rfind("emloc_map radio --floor", 0), 0u) << map->metadata.provenance.command;
  r = RunCli({"info", out.string()});
  EXPECT_NE(r.out.find("kind:                         radio\n"), std::string::npos) << r.out;
  r = RunCli({"radio", "--floor", floor.string(), "--exclude", "5ddba02ac5b77e0006b179f8.txt.gz", "--out", out.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("radio map of 7 mapping walks"), std::string::npos) << r.out;

  fs::create_directories(tmp.path() / "empty");
  const fs::path none = tmp.path() / "none.emloc";
  r = RunCli({"radio", "--floor", (tmp.path() / "empty").string(), "--out", none.string()});
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(Lines(r.err), 2u) << r.err;  // the progress line and the error
  EXPECT_NE(r.err.find("emloc_map: error: "), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(none));
  EXPECT_EQ(RunCli({"radio", "--floor", (tmp.path() / "absent").string(), "--out", none.string()}).code, 2);
}

TEST(MapCli, UsageErrorsExitTwo) {
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"frobnicate"}, std::vector<std::string>{"info"},
        std::vector<std::string>{"info", "a", "b"}, std::vector<std::string>{"info", "--xml", "a"},
        std::vector<std::string>{"synth", "--nodes", "3", "out"},
        std::vector<std::string>{"synth", "--nodes", "x", "--points", "3", "out"},
        std::vector<std::string>{"synth", "--nodes", "0", "--points", "3", "out"},
        std::vector<std::string>{"synth", "--nodes"}}) {
    const Result r = RunCli(args);
    EXPECT_EQ(r.code, 2) << args[0];
    EXPECT_EQ(Lines(r.err), 1u) << r.err;
    EXPECT_EQ(r.err.rfind("emloc_map: error: ", 0), 0u) << r.err;
  }
  const Result none = RunCli({});
  EXPECT_EQ(none.code, 2);
  EXPECT_EQ(none.err, "emloc_map: error: missing command (see emloc_map --help)\n");
  EXPECT_EQ(RunCli({"frobnicate"}).err, "emloc_map: error: unknown command 'frobnicate' (see emloc_map --help)\n");
  // Intrinsics held fixed need the calibration to hold.
  const Result fixed = RunCli({"build", "--intrinsics", "fixed", "--images", "imgs", "--workspace", "ws", "--out", "m"});
  EXPECT_EQ(fixed.code, 2);
  EXPECT_NE(fixed.err.find("intrinsics fixed needs camera_params"), std::string::npos) << fixed.err;
}

TEST(MapCli, HelpPrintsUsage) {
  Result r = RunCli({"--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("Usage: emloc_map"), std::string::npos) << r.out;
  for (const char* command : {"info", "verify", "synth", "build", "densify", "export", "simulate-sidechannels"}) {
    EXPECT_NE(r.out.find(std::string("\n  ") + command + " "), std::string::npos) << command << "\n" << r.out;
  }
  r = RunCli({"info", "--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("Usage: emloc_map info [OPTIONS] MAP"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("--json"), std::string::npos) << r.out;
  r = RunCli({"synth", "--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("SYNTHETIC"), std::string::npos);
}

}  // namespace
}  // namespace emloc::mapping

namespace emloc::mapping {
namespace {

TEST(MapCli, DensifyBadInput) {
  testing::TempDir dir;
  const Result help = RunCli({"densify", "--help"});
  EXPECT_EQ(help.code, 0);
  EXPECT_NE(help.out.find("--workspace"), std::string::npos);
  const Result missing = RunCli({"densify", "--map", "x.emloc"});
  EXPECT_EQ(missing.code, 2);
  EXPECT_EQ(missing.err, "emloc_map: error: densify: --workspace is required (see emloc_map densify --help)\n");
  const Result absent = RunCli({"densify", "--map", (dir.path() / "none.emloc").string(),
                                "--workspace", dir.path().string(), "--out",
                                (dir.path() / "out.emloc").string()});
  EXPECT_EQ(absent.code, 1);
  EXPECT_EQ(Lines(absent.err), 1u) << absent.err;
  EXPECT_NE(absent.err.find("none.emloc"), std::string::npos) << absent.err;

  // A map whose images are not in the workspace: no depth map, an error naming an image, no OUT.
  core::SyntheticMapOptions options;
  options.num_nodes = 6;
  options.num_points = 300;
  core::Map map = core::MakeSyntheticMap(options);
  const fs::path in = dir.path() / "in.emloc";
  std::string error;
  ASSERT_TRUE(core::WriteMap(map, in, &error)) << error;
  const fs::path out = dir.path() / "out.emloc";
  const Result no_images = RunCli({"densify", "--map", in.string(), "--workspace",
                                   dir.path().string(), "--out", out.string(), "--colmap",
                                   (dir.path() / "no_colmap").string()});
  EXPECT_EQ(no_images.code, 1) << no_images.out;
  EXPECT_NE(no_images.err.find("densify: dense: no depth map could be computed"), std::string::npos)
      << no_images.err;
  EXPECT_EQ(Lines(no_images.err), 1u) << no_images.err;
  EXPECT_FALSE(fs::exists(out));

  // A map that already has ray-cast visibility is refused (its SfM-only numbers are gone).
  map.metadata.provenance.tool_version =
      "0.1.0 (graph: COLMAP SfM; visibility: SfM observations + dense ray-casting against ...)";
  ASSERT_TRUE(core::WriteMap(map, in, &error)) << error;
  const Result twice = RunCli({"densify", "--map", in.string(), "--workspace", dir.path().string(),
                               "--out", out.string()});
  EXPECT_EQ(twice.code, 1);
  EXPECT_NE(twice.err.find("already has ray-cast visibility"), std::string::npos) << twice.err;
  EXPECT_FALSE(fs::exists(out));
  const Result same = RunCli({"densify", "--map", in.string(), "--workspace", dir.path().string(),
                              "--out", in.string()});
  EXPECT_EQ(same.code, 2);
}

}  // namespace
}  // namespace emloc::mapping
