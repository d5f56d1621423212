#include "emloc/core/map_io.h"

#include <fcntl.h>
#include <gtest/gtest.h>
#include <linux/fs.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <random>
#include <sstream>

#include "emloc/core/synthetic_map.h"
#include "idl/map/emloc_map.pb.h"
#include "tests/testing/test_env.h"

namespace emloc::core {
namespace {
namespace fs = std::filesystem;

constexpr char kName[] = "map.emloc";

// A small map exercising every field: several point blocks, colourless points, a loop edge,
// a trace without images, full provenance.
Map TestMap() {
  SyntheticMapOptions options;
  options.num_nodes = 12;
  options.num_points = 2600;
  options.num_traces = 3;
  Map map = MakeSyntheticMap(options);
  for (size_t i = 0; i < map.points.size(); i += 7) map.points[i].rgb.reset();
  Edge loop = map.edges.back();
  loop.edge_id = 1000;
  loop.from_node_id = 0;
  loop.to_node_id = 11;
  loop.from_from_to = map.nodes[0].world_from_camera.Inverse() * map.nodes[11].world_from_camera;
  loop.kind = EdgeKind::kLoop;
  loop.information(0, 1) = loop.information(1, 0) = 0.5;
  map.edges.push_back(loop);
  map.traces.push_back(Trace{7, "radio_only", false, true, true, true});
  map.metadata.provenance.command = "emloc_map build --traces a b";
  map.metadata.provenance.source_traces.push_back("/data/radio_only");
  map.metadata.provenance.dropped_cameras = {
      {"walk/frame00056.jpg", "chain jump: 1.71 and 1.69 from frame00055.jpg and frame00057.jpg"},
      {"walk/frame00090.jpg", "too few observations: 9 registered 3D points observed (minimum 15)"}};
  map.metadata.scale_factor = 0.37;
  map.metadata.scale_source = ScaleSource::kPdr;
  return map;
}

MapWriteOptions SmallBlocks() {
  MapWriteOptions options;
  options.points_per_block = 500;
  options.edges_per_block = 4;
  options.fingerprints_per_block = 8;
  return options;
}

std::string WriteToString(const Map& map, const MapWriteOptions& options = SmallBlocks()) {
  std::ostringstream out;
  std::string error;
  EXPECT_TRUE(WriteMap(map, out, &error, options)) << error;
  return out.str();
}

std::optional<Map> ReadBytes(const std::string& bytes, std::string* error) {
  std::istringstream in(bytes);
  return ReadMap(in, error, kName);
}

// Chunk boundaries of a well-formed file: offset of every chunk header (in order).
struct ChunkInfo {
  uint64_t offset;
  uint32_t type;
  uint64_t length;
};

std::vector<ChunkInfo> Chunks(const std::string& bytes) {
  std::vector<ChunkInfo> chunks;
  uint64_t offset = kMapFileHeaderSize;
  while (offset < bytes.size()) {
    const ChunkHeader h = DecodeChunkHeader(bytes.data() + offset);
    chunks.push_back({offset, h.type, h.length});
    offset += kChunkHeaderSize + h.length;
  }
  EXPECT_EQ(offset, bytes.size());
  return chunks;
}

// Rebuilds a file from chunk payloads (without Index and Footer), computing a fresh index,
// CRCs and footer: lets tests plant CRC-valid but semantically broken chunks.
std::string Assemble(const std::vector<std::pair<uint32_t, std::string>>& chunks) {
  std::string out = EncodeFileHeader(kMapFormatVersion);
  proto::Index index;
  for (const auto& [type, payload] : chunks) {
    const uint32_t chunk = static_cast<uint32_t>(index.chunks_size());
    proto::ChunkEntry* entry = index.add_chunks();
    entry->set_type(type);
    entry->set_offset(out.size());
    entry->set_length(payload.size());
    if (type == static_cast<uint32_t>(ChunkType::kNode)) {
      proto::Node node;
      EXPECT_TRUE(node.ParseFromString(payload));
      proto::NodeIndexEntry* n = index.add_nodes();
      n->set_node_id(node.node_id());
      n->set_chunk(chunk);
      n->set_num_visible_points(node.visible_point_ids_size());
    } else if (type == static_cast<uint32_t>(ChunkType::kPointBlock)) {
      proto::PointBlock block;
      EXPECT_TRUE(block.ParseFromString(payload));
      proto::PointBlockIndexEntry* b = index.add_point_blocks();
      b->set_chunk(chunk);
      b->set_first_point_id(block.point_ids(0));
      b->set_last_point_id(block.point_ids(block.point_ids_size() - 1));
      b->set_num_points(block.point_ids_size());
    }
    out += EncodeChunkHeader(type, payload) + payload;
  }
  const uint64_t index_offset = out.size();
  const std::string index_bytes = index.SerializeAsString();
  out += EncodeChunkHeader(static_cast<uint32_t>(ChunkType::kIndex), index_bytes) + index_bytes;
  const std::string footer = EncodeFooterPayload(index_offset);
  out += EncodeChunkHeader(static_cast<uint32_t>(ChunkType::kFooter), footer) + footer;
  return out;
}

std::vector<std::pair<uint32_t, std::string>> Split(const std::string& bytes) {
  std::vector<std::pair<uint32_t, std::string>> out;
  for (const ChunkInfo& c : Chunks(bytes)) {
    if (c.type == static_cast<uint32_t>(ChunkType::kIndex) ||
        c.type == static_cast<uint32_t>(ChunkType::kFooter)) {
      continue;
    }
    out.emplace_back(c.type, bytes.substr(c.offset + kChunkHeaderSize, c.length));
  }
  return out;
}

void ExpectMapsEqual(const Map& expected, const Map& actual) {
  EXPECT_TRUE(expected.metadata == actual.metadata);
  EXPECT_TRUE(expected.cameras == actual.cameras);
  EXPECT_TRUE(expected.traces == actual.traces);
  EXPECT_TRUE(expected.models == actual.models);
  ASSERT_EQ(expected.nodes.size(), actual.nodes.size());
  for (size_t i = 0; i < expected.nodes.size(); ++i) {
    EXPECT_TRUE(expected.nodes[i] == actual.nodes[i]) << "node " << i;
  }
  ASSERT_EQ(expected.points.size(), actual.points.size());
  for (size_t i = 0; i < expected.points.size(); ++i) {
    ASSERT_TRUE(expected.points[i] == actual.points[i]) << "point " << i;
  }
  EXPECT_TRUE(expected.edges == actual.edges);
  EXPECT_TRUE(expected.fingerprints == actual.fingerprints);
  EXPECT_TRUE(expected == actual);
}

bool Contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

std::vector<fs::path> Listing(const fs::path& dir) {
  std::vector<fs::path> entries;
  for (const auto& e : fs::directory_iterator(dir)) entries.push_back(e.path().filename());
  std::sort(entries.begin(), entries.end());
  return entries;
}

std::string ReadFileBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

TEST(MapIo, RoundTripFile) {
  testing::TempDir dir;
  const Map map = TestMap();
  const fs::path path = dir.path() / "map.emloc";
  std::string error;
  ASSERT_TRUE(WriteMap(map, path, &error, SmallBlocks())) << error;
  const std::optional<Map> read = ReadMap(path, &error);
  ASSERT_TRUE(read.has_value()) << error;
  ExpectMapsEqual(map, *read);
  EXPECT_EQ(Listing(dir.path()), std::vector<fs::path>{"map.emloc"});  // no temporary left
  // Default block sizes (one point block) read back the same.
  ASSERT_TRUE(WriteMap(map, path, &error)) << error;
  ExpectMapsEqual(map, *ReadMap(path, &error));
}

TEST(MapIo, RoundTripStreamAtAnOffset) {
  const Map map = TestMap();
  std::ostringstream out;
  out << "prefix bytes";
  std::string error;
  ASSERT_TRUE(WriteMap(map, out, &error, SmallBlocks())) << error;
  std::istringstream in(out.str());
  in.seekg(12);
  const std::optional<Map> read = ReadMap(in, &error, kName);
  ASSERT_TRUE(read.has_value()) << error;
  ExpectMapsEqual(map, *read);
}

TEST(MapIo, PointsAreStoredInIdOrder) {
  Map map = TestMap();
  std::mt19937 rng(testing::kRandomSeed);
  std::shuffle(map.points.begin(), map.points.end(), rng);
  std::string error;
  const std::optional<Map> read = ReadBytes(WriteToString(map), &error);
  ASSERT_TRUE(read.has_value()) << error;
  std::sort(map.points.begin(), map.points.end(),
            [](const Point& a, const Point& b) { return a.point_id < b.point_id; });
  ExpectMapsEqual(map, *read);
}

TEST(MapIo, LayoutMatchesTheDocumentation) {
  const std::string bytes = WriteToString(TestMap());
  EXPECT_EQ(bytes.substr(0, 8), "EMLOCMAP");
  EXPECT_EQ(DecodeU32(bytes.data() + 8), kMapFormatVersion);
  const std::vector<ChunkInfo> chunks = Chunks(bytes);
  ASSERT_GE(chunks.size(), 4u);
  EXPECT_EQ(chunks.front().type, uint32_t(ChunkType::kHeader));
  EXPECT_EQ(chunks[chunks.size() - 2].type, uint32_t(ChunkType::kIndex));
  EXPECT_EQ(chunks.back().type, uint32_t(ChunkType::kFooter));
  EXPECT_EQ(chunks.back().offset, bytes.size() - kFooterChunkSize);
  EXPECT_EQ(DecodeU64(bytes.data() + chunks.back().offset + kChunkHeaderSize),
            chunks[chunks.size() - 2].offset);
  EXPECT_EQ(bytes.substr(bytes.size() - 8), "EMLOCEND");
  size_t nodes = 0, blocks = 0;
  for (const ChunkInfo& c : chunks) {
    nodes += c.type == uint32_t(ChunkType::kNode);
    blocks += c.type == uint32_t(ChunkType::kPointBlock);
    const std::string payload = bytes.substr(c.offset + kChunkHeaderSize, c.length);
    EXPECT_EQ(DecodeU32(bytes.data() + c.offset + 12), Crc32(payload.data(), payload.size()));
  }
  EXPECT_EQ(nodes, 12u);  // one chunk per node
  EXPECT_EQ(blocks, 6u);  // 2600 points in blocks of 500
}

TEST(MapIo, DroppedCamerasRoundTripAndAreChecked) {
  Map map = TestMap();
  ASSERT_EQ(map.metadata.provenance.dropped_cameras.size(), 2u);
  std::string error;
  const std::optional<Map> read = ReadBytes(WriteToString(map), &error);
  ASSERT_TRUE(read.has_value()) << error;
  EXPECT_EQ(read->metadata.format_version, kMapFormatVersion);
  EXPECT_TRUE(read->metadata.provenance.dropped_cameras == map.metadata.provenance.dropped_cameras);
  map.metadata.provenance.dropped_cameras[1].image_name.clear();
  EXPECT_FALSE(map.Validate(&error));
  EXPECT_EQ(error, "metadata: dropped camera 1 has no image name");
}

TEST(MapIo, KindAndFingerprintSettingsRoundTripAndAreChecked) {
  Map map = TestMap();
  map.metadata.units = "m";
  map.metadata.scale_source = ScaleSource::kGroundTruth;
  map.metadata.kind = MapKind::kRadio;
  map.metadata.fingerprint_settings = FingerprintSettings{3'000'000'000, 16.0, -100.0, 10.0, 0.5, 6, true};
  std::string error;
  const std::optional<Map> read = ReadBytes(WriteToString(map), &error);
  ASSERT_TRUE(read.has_value()) << error;
  EXPECT_EQ(read->metadata.kind, MapKind::kRadio);
  ASSERT_TRUE(read->metadata.fingerprint_settings.has_value());
  EXPECT_TRUE(*read->metadata.fingerprint_settings == *map.metadata.fingerprint_settings);
  EXPECT_TRUE(*read == map);
  MapReader reader;
  ASSERT_TRUE(reader.Open(std::make_unique<std::istringstream>(WriteToString(map)), kName, &error)) << error;
  EXPECT_EQ(reader.Summary().kind, MapKind::kRadio);

  Map bad = map;
  bad.metadata.units = "unknown";
  bad.metadata.scale_source = ScaleSource::kNone;
  EXPECT_FALSE(bad.Validate(&error));
  EXPECT_EQ(error, "metadata: a radio map is in metres (units \"m\")");
  bad = map;
  bad.metadata.kind = static_cast<MapKind>(7);
  EXPECT_FALSE(bad.Validate(&error));
  EXPECT_EQ(error, "metadata: invalid map kind 7");
  bad = map;
  bad.metadata.fingerprint_settings->magnetic_spacing = std::nan("");
  EXPECT_FALSE(bad.Validate(&error));
  EXPECT_NE(error.find("fingerprint settings must be finite"), std::string::npos) << error;
}

// Format version 4: a fingerprint's source (measured or simulated) and the scale's uncertainty
// round trip and are checked; the stored version-2 and version-3 seeds read with sources unknown
// and no uncertainty.
TEST(MapIo, FingerprintSourcesAndScaleSigmaRoundTripAndOlderFilesRead) {
  Map map = TestMap();
  ASSERT_GE(map.fingerprints.size(), 2u);
  map.metadata.units = "m";
  map.metadata.scale_source = ScaleSource::kOdometry;
  map.metadata.scale_factor = 5.05;
  map.metadata.scale_sigma = 0.0125;
  map.fingerprints[0].source = FingerprintSource::kMeasured;
  map.fingerprints[1].source = FingerprintSource::kSimulated;
  std::string error;
  const std::optional<Map> read = ReadBytes(WriteToString(map), &error);
  ASSERT_TRUE(read.has_value()) << error;
  EXPECT_EQ(read->metadata.scale_source, ScaleSource::kOdometry);
  EXPECT_EQ(read->metadata.scale_sigma, 0.0125);
  EXPECT_EQ(read->fingerprints[0].source, FingerprintSource::kMeasured);
  EXPECT_EQ(read->fingerprints[1].source, FingerprintSource::kSimulated);
  EXPECT_TRUE(*read == map);
  const MapSummary summary = Summarize(*read);
  ASSERT_TRUE(summary.fingerprints_by_source.has_value());
  EXPECT_EQ((*summary.fingerprints_by_source)[2], 1u);
  EXPECT_EQ((*summary.fingerprints_by_source)[1], map.fingerprints.size() - 1);  // synthetic: simulated
  EXPECT_EQ(ScaleSourceName(ScaleSource::kOdometry), "odometry");
  EXPECT_EQ(ScaleSourceFromName("odometry"), ScaleSource::kOdometry);

  Map bad = map;
  bad.metadata.scale_sigma = -1.0;
  EXPECT_FALSE(bad.Validate(&error));
  EXPECT_EQ(error, "metadata: scale sigma must be finite and >= 0");
  bad = map;
  bad.fingerprints[0].source = static_cast<FingerprintSource>(9);
  EXPECT_FALSE(bad.Validate(&error));
  EXPECT_NE(error.find("invalid source 9"), std::string::npos) << error;

  for (const auto& [name, version] : {std::pair<const char*, uint32_t>{"synthetic_3n_20p_v2.emloc", 2u},
                                      {"synthetic_3n_20p_v3.emloc", 3u}}) {
    const fs::path path = testing::SourceDir() / "tests/fuzz/corpus/map" / name;
    const std::optional<Map> old = ReadMap(path, &error);
    ASSERT_TRUE(old.has_value()) << error;
    EXPECT_EQ(old->metadata.format_version, version) << name;
    EXPECT_EQ(old->metadata.scale_sigma, 0.0) << name;
    ASSERT_FALSE(old->fingerprints.empty()) << name;
    for (const Fingerprint& f : old->fingerprints) EXPECT_EQ(f.source, FingerprintSource::kUnknown) << name;
    EXPECT_EQ(old->metadata.kind, MapKind::kCamera) << name;
  }
}

// data/sample/corridor_floor1/corridor_map.emloc was written by a version-1 build (before the
// dropped-camera list): it still reads, fully and lazily, with an empty list, and written again
// it becomes a file of the current version with the same content.
TEST(MapIo, BundledVersion1MapReads) {
  const fs::path path = testing::SourceDir() / "data/sample/corridor_floor1/corridor_map.emloc";
  const std::string bytes = ReadFileBytes(path);
  ASSERT_GT(bytes.size(), 12u) << path;
  ASSERT_EQ(DecodeU32(bytes.data() + 8), 1u);
  std::string error;
  const std::optional<Map> map = ReadMap(path, &error);
  ASSERT_TRUE(map.has_value()) << error;
  EXPECT_EQ(map->metadata.format_version, 1u);
  EXPECT_TRUE(map->metadata.provenance.dropped_cameras.empty());
  EXPECT_EQ(map->metadata.kind, MapKind::kCamera);  // format version 3's fields, absent
  EXPECT_FALSE(map->metadata.fingerprint_settings.has_value());
  EXPECT_EQ(map->nodes.size(), 250u);
  EXPECT_TRUE(map->Validate(&error)) << error;
  MapReader reader;
  ASSERT_TRUE(reader.Open(path, &error)) << error;
  EXPECT_EQ(reader.Summary().format_version, 1u);
  EXPECT_TRUE(reader.metadata().provenance.dropped_cameras.empty());

  const std::optional<Map> again = ReadBytes(WriteToString(*map), &error);
  ASSERT_TRUE(again.has_value()) << error;
  EXPECT_EQ(again->metadata.format_version, kMapFormatVersion);
  Map expected = *map;
  expected.metadata.format_version = kMapFormatVersion;
  EXPECT_TRUE(expected == *again);
}

TEST(MapIo, TruncationAtEveryBoundaryAndInside) {
  const std::string bytes = WriteToString(TestMap());
  std::vector<uint64_t> offsets = {0, 1, 7, 8, 11};
  for (const ChunkInfo& c : Chunks(bytes)) {
    for (uint64_t delta : {uint64_t{0}, uint64_t{1}, uint64_t{4}, uint64_t{15}, uint64_t{16},
                           kChunkHeaderSize + c.length / 2, kChunkHeaderSize + c.length - 1}) {
      if (c.offset + delta < bytes.size()) offsets.push_back(c.offset + delta);
    }
  }
  offsets.push_back(bytes.size() - 1);
  for (uint64_t offset : offsets) {
    std::string error;
    const std::string truncated = bytes.substr(0, offset);
    EXPECT_FALSE(ReadBytes(truncated, &error).has_value()) << "truncated at " << offset;
    EXPECT_EQ(error.rfind(std::string(kName) + ": ", 0), 0u) << error;
    if (offset >= kMapFileHeaderSize) {
      EXPECT_TRUE(Contains(error, "truncated") || Contains(error, "exceeds")) << error;
    }
    MapReader reader;
    error.clear();
    EXPECT_FALSE(reader.Open(std::make_unique<std::istringstream>(truncated), kName, &error));
    EXPECT_FALSE(error.empty());
  }
}

TEST(MapIo, EverySampledBitFlipIsDetected) {
  const Map map = TestMap();
  const std::string bytes = WriteToString(map);
  std::vector<uint32_t> all_point_ids;
  for (const Point& p : map.points) all_point_ids.push_back(p.point_id);
  std::vector<uint64_t> offsets = {0, 3, 7, 8, 9, 11};
  for (const ChunkInfo& c : Chunks(bytes)) {
    // type, length (low and high bytes), CRC, and payload start / middle / end.
    for (uint64_t delta : {uint64_t{0}, uint64_t{4}, uint64_t{11}, uint64_t{13}, kChunkHeaderSize,
                           kChunkHeaderSize + c.length / 3, kChunkHeaderSize + c.length / 2,
                           kChunkHeaderSize + c.length - 1}) {
      if (delta < kChunkHeaderSize + c.length) offsets.push_back(c.offset + delta);
    }
  }
  for (uint64_t offset : offsets) {
    std::string corrupt = bytes;
    corrupt[offset] ^= static_cast<char>(1 << (offset % 8));
    std::string error;
    EXPECT_FALSE(ReadBytes(corrupt, &error).has_value()) << "flip at byte " << offset;
    if (offset < 8) {
      EXPECT_TRUE(Contains(error, "bad magic")) << error;
    } else if (offset < kMapFileHeaderSize) {
      // An unknown version, or another known one than the Header chunk's.
      EXPECT_TRUE(Contains(error, "unsupported format version") || Contains(error, "differs from the file header's"))
          << error;
    } else {
      EXPECT_TRUE(Contains(error, "chunk")) << "flip at byte " << offset << ": " << error;
    }
    // A lazy reader also notices, at Open or at the latest when it loads the damaged chunk.
    MapReader reader;
    bool detected = !reader.Open(std::make_unique<std::istringstream>(corrupt), kName, &error);
    if (!detected) {
      for (uint32_t id : reader.NodeIds()) detected |= !reader.LoadNodeShard(id, &error);
      detected |= !reader.LoadPoints(all_point_ids, &error);
      detected |= !reader.LoadEdges(&error);
      detected |= !reader.LoadFingerprints(&error);
    }
    EXPECT_TRUE(detected) << "flip at byte " << offset << " not seen lazily";
  }
}

TEST(MapIo, RandomDamageNeverCrashesOrThrows) {
  const std::string bytes = WriteToString(TestMap());
  std::mt19937 rng(testing::kRandomSeed);
  std::uniform_int_distribution<size_t> position(0, bytes.size() - 1);
  std::uniform_int_distribution<int> byte(0, 255), run(1, 64);
  for (int trial = 0; trial < 300; ++trial) {
    std::string corrupt = bytes;
    const size_t start = position(rng);
    for (int i = 0, n = run(rng); i < n && start + i < corrupt.size(); ++i) {
      corrupt[start + i] = static_cast<char>(byte(rng));
    }
    if (trial % 3 == 0) corrupt.resize(position(rng));  // and truncate a third of them
    std::string error;
    std::optional<Map> read;
    EXPECT_NO_THROW(read = ReadBytes(corrupt, &error));
    if (corrupt == bytes) continue;  // the random bytes happened to match
    EXPECT_FALSE(read.has_value()) << "trial " << trial;
    EXPECT_FALSE(error.empty());
    MapReader reader;
    EXPECT_NO_THROW({
      if (reader.Open(std::make_unique<std::istringstream>(corrupt), kName, &error)) {
        for (uint32_t id : reader.NodeIds()) reader.LoadNodeShard(id, &error);
        reader.LoadEdges(&error);
        reader.LoadFingerprints(&error);
      }
    });
  }
}

TEST(MapIo, CrcMismatchMessageNamesChunkAndValues) {
  const std::string bytes = WriteToString(TestMap());
  const std::vector<ChunkInfo> chunks = Chunks(bytes);
  const ChunkInfo& block = chunks[3];
  ASSERT_EQ(block.type, uint32_t(ChunkType::kPointBlock));
  std::string corrupt = bytes;
  corrupt[block.offset + kChunkHeaderSize + 100] ^= 0x10;
  std::string error;
  EXPECT_FALSE(ReadBytes(corrupt, &error).has_value());
  const std::string expected_prefix = std::string(kName) + ": chunk 3 (PointBlock) at byte " +
                                      std::to_string(block.offset) + ": CRC mismatch (stored 0x";
  EXPECT_EQ(error.rfind(expected_prefix, 0), 0u) << error;
  EXPECT_TRUE(Contains(error, ", computed 0x")) << error;
}

TEST(MapIo, FileLevelErrors) {
  const std::string bytes = WriteToString(TestMap());
  std::string error;

  EXPECT_FALSE(ReadBytes("", &error).has_value());
  EXPECT_EQ(error, std::string(kName) + ": empty file (0 bytes)");

  std::string bad_magic = bytes;
  bad_magic.replace(0, 8, "PK\x03\x04zzzz");
  EXPECT_FALSE(ReadBytes(bad_magic, &error).has_value());
  EXPECT_TRUE(Contains(error, "bad magic")) << error;

  std::string version = bytes;
  version[8] = 5;
  EXPECT_FALSE(ReadBytes(version, &error).has_value());
  EXPECT_EQ(error, std::string(kName) +
                       ": unsupported format version 5: written by a newer EM-LOC build (this "
                       "build reads versions 1 to 4)");
  version[8] = 0;
  EXPECT_FALSE(ReadBytes(version, &error).has_value());
  EXPECT_EQ(error, std::string(kName) +
                       ": unsupported format version 0 (this build reads versions 1 to 4)");
  // A version-1 file header over a current-version Header chunk.
  version[8] = 1;
  EXPECT_FALSE(ReadBytes(version, &error).has_value());
  EXPECT_TRUE(Contains(error, "chunk 0 (Header) at byte 12: metadata format version " +
                              std::to_string(kMapFormatVersion) + " differs from the file header's 1"))
      << error;
  {
    MapReader reader;
    auto stream = std::make_unique<std::istringstream>(version);
    EXPECT_FALSE(reader.Open(std::move(stream), kName, &error));
    EXPECT_TRUE(Contains(error, "differs from the file header's 1")) << error;
    version[8] = static_cast<char>(kMapFormatVersion + 1);
    stream = std::make_unique<std::istringstream>(version);
    EXPECT_FALSE(reader.Open(std::move(stream), kName, &error));
    EXPECT_TRUE(Contains(error, "written by a newer EM-LOC build")) << error;
  }

  EXPECT_FALSE(ReadBytes("EMLOC", &error).has_value());
  EXPECT_TRUE(Contains(error, "truncated file header")) << error;

  testing::TempDir dir;
  EXPECT_FALSE(ReadMap(dir.path() / "missing.emloc", &error).has_value());
  EXPECT_TRUE(Contains(error, "missing.emloc: cannot open")) << error;
  EXPECT_FALSE(ReadMap(dir.path(), &error).has_value());
  EXPECT_TRUE(Contains(error, "is a directory")) << error;
  { std::ofstream empty(dir.path() / "empty.emloc"); }
  EXPECT_FALSE(ReadMap(dir.path() / "empty.emloc", &error).has_value());
  EXPECT_TRUE(Contains(error, "empty.emloc: empty file")) << error;
  MapReader reader;
  EXPECT_FALSE(reader.Open(dir.path() / "empty.emloc", &error));
  EXPECT_TRUE(Contains(error, "empty file")) << error;
}

TEST(MapIo, LengthFieldClaimingATerabyteIsRejectedWithoutAllocating) {
  const std::string bytes = WriteToString(TestMap());
  const std::vector<ChunkInfo> chunks = Chunks(bytes);
  for (size_t i : {size_t{0}, size_t{2}, chunks.size() - 2}) {
    std::string corrupt = bytes;
    std::string length;
    AppendU64(uint64_t{1} << 40, &length);
    corrupt.replace(chunks[i].offset + 4, 8, length);
    std::string error;
    EXPECT_FALSE(ReadBytes(corrupt, &error).has_value());
    EXPECT_TRUE(Contains(error, "chunk " + std::to_string(i) + " (")) << error;
    EXPECT_TRUE(Contains(error, "payload length 1099511627776 exceeds")) << error;
  }
}

TEST(MapIo, DanglingReferencesAndOutOfRangeIds) {
  const Map good = TestMap();
  MapWriteOptions unchecked = SmallBlocks();
  unchecked.validate = false;
  struct Case {
    const char* expected;
    std::function<void(Map*)> mutate;
  };
  const std::vector<Case> cases = {
      {"(Node) at byte", [](Map* m) { m->nodes[2].camera_id = 99; }},
      {"camera 99 does not exist", [](Map* m) { m->nodes[2].camera_id = 99; }},
      {"visible point 4000000000 does not exist",
       [](Map* m) { m->nodes[5].visible_point_ids.push_back(4000000000u); }},
      {"(EdgeBlock) at byte", [](Map* m) { m->edges[3].from_node_id = 500; }},
      {"node 500 does not exist", [](Map* m) { m->edges[3].from_node_id = 500; }},
      {"model 3 does not exist", [](Map* m) { m->nodes[0].model_id = 3; }},
      {"(FingerprintBlock) at byte", [](Map* m) { m->fingerprints[4].owner_id = 9999; }},
      {"node 3 listed twice", [](Map* m) { m->nodes[4].node_id = 3; }},
  };
  for (const Case& c : cases) {
    Map map = good;
    c.mutate(&map);
    std::string error;
    std::string why;
    ASSERT_FALSE(map.Validate(&why));
    std::ostringstream refused;
    EXPECT_FALSE(WriteMap(map, refused, &error, SmallBlocks()));
    EXPECT_TRUE(Contains(error, "invalid map")) << error;
    EXPECT_FALSE(ReadBytes(WriteToString(map, unchecked), &error).has_value()) << c.expected;
    EXPECT_TRUE(Contains(error, c.expected)) << "expected \"" << c.expected << "\" in: " << error;
  }
}

TEST(MapIo, NonFiniteValuesAreRejected) {
  MapWriteOptions unchecked = SmallBlocks();
  unchecked.validate = false;
  std::string error;

  Map map = TestMap();
  map.nodes[4].world_from_camera.rotation.x() = std::nan("");
  EXPECT_FALSE(ReadBytes(WriteToString(map, unchecked), &error).has_value());
  EXPECT_TRUE(Contains(error, "(Node) at byte")) << error;
  EXPECT_TRUE(Contains(error, "node 4: world_from_camera is not finite")) << error;

  map = TestMap();
  map.points[1234].point_in_world.y() = INFINITY;
  EXPECT_FALSE(ReadBytes(WriteToString(map, unchecked), &error).has_value());
  EXPECT_TRUE(Contains(error, "(PointBlock)")) << error;
  EXPECT_TRUE(Contains(error, "point 1234: position is not finite")) << error;

  map = TestMap();
  map.edges[0].information(2, 2) = std::nan("");
  EXPECT_FALSE(ReadBytes(WriteToString(map, unchecked), &error).has_value());
  EXPECT_TRUE(Contains(error, "(EdgeBlock)") && Contains(error, "not finite")) << error;

  map = TestMap();
  map.fingerprints[2].wifi.at(0).mean_rssi_dbm = std::nanf("");
  EXPECT_FALSE(ReadBytes(WriteToString(map, unchecked), &error).has_value());
  EXPECT_TRUE(Contains(error, "(FingerprintBlock)") && Contains(error, "RSSI")) << error;

  map = TestMap();
  map.nodes[1].world_from_camera.rotation.coeffs() *= 2.0;
  EXPECT_FALSE(ReadBytes(WriteToString(map, unchecked), &error).has_value());
  EXPECT_TRUE(Contains(error, "not a unit quaternion")) << error;
}

TEST(MapIo, WrongDescriptorSizeAndUnparsablePayload) {
  const std::string bytes = WriteToString(TestMap());
  auto chunks = Split(bytes);
  // Sanity: reassembling unchanged chunks reproduces the writer's bytes exactly.
  ASSERT_EQ(Assemble(chunks), bytes);

  auto broken = chunks;
  proto::PointBlock block;
  ASSERT_EQ(broken[2].first, uint32_t(ChunkType::kPointBlock));
  ASSERT_TRUE(block.ParseFromString(broken[2].second));
  block.mutable_descriptors()->resize(block.descriptors().size() - 1);
  broken[2].second = block.SerializeAsString();
  std::string error;
  EXPECT_FALSE(ReadBytes(Assemble(broken), &error).has_value());
  EXPECT_TRUE(Contains(error, "chunk 2 (PointBlock)")) << error;
  EXPECT_TRUE(Contains(error, "wrong descriptor size")) << error;

  // A node payload replaced by bytes that are no protobuf message, with a matching CRC.
  size_t node_chunk = 0;
  while (chunks[node_chunk].first != uint32_t(ChunkType::kNode)) ++node_chunk;
  const ChunkInfo info = Chunks(bytes)[node_chunk];
  const std::string garbage(info.length, '\xff');
  std::string corrupt = bytes;
  corrupt.replace(info.offset, kChunkHeaderSize + garbage.size(),
                  EncodeChunkHeader(uint32_t(ChunkType::kNode), garbage) + garbage);
  EXPECT_FALSE(ReadBytes(corrupt, &error).has_value());
  EXPECT_TRUE(Contains(error, "chunk " + std::to_string(node_chunk) + " (Node)")) << error;
  EXPECT_TRUE(Contains(error, "protobuf parse failure")) << error;
}

TEST(MapIo, UnknownChunkTypesAreSkipped) {
  const Map map = TestMap();
  auto chunks = Split(WriteToString(map));
  chunks.insert(chunks.begin() + 3, {uint32_t{4242}, std::string("from a newer writer")});
  chunks.push_back({uint32_t{77}, std::string()});
  const std::string bytes = Assemble(chunks);
  std::string error;
  const std::optional<Map> read = ReadBytes(bytes, &error);
  ASSERT_TRUE(read.has_value()) << error;
  ExpectMapsEqual(map, *read);
  MapReader reader;
  ASSERT_TRUE(reader.Open(std::make_unique<std::istringstream>(bytes), kName, &error)) << error;
  const auto shard = reader.LoadNodeShard(map.nodes[6].node_id, &error);
  ASSERT_TRUE(shard.has_value()) << error;
  EXPECT_TRUE(shard->node == map.nodes[6]);
}

TEST(MapIo, IndexDisagreeingWithChunksIsAnError) {
  const std::string bytes = WriteToString(TestMap());
  const std::vector<ChunkInfo> chunks = Chunks(bytes);
  const ChunkInfo& index_chunk = chunks[chunks.size() - 2];
  proto::Index index;
  ASSERT_TRUE(index.ParseFromString(
      bytes.substr(index_chunk.offset + kChunkHeaderSize, index_chunk.length)));
  index.mutable_nodes(3)->set_num_visible_points(index.nodes(3).num_visible_points() + 1);
  const std::string payload = index.SerializeAsString();
  ASSERT_EQ(payload.size(), index_chunk.length);
  std::string corrupt = bytes;
  corrupt.replace(index_chunk.offset, kChunkHeaderSize + payload.size(),
                  EncodeChunkHeader(uint32_t(ChunkType::kIndex), payload) + payload);
  std::string error;
  EXPECT_FALSE(ReadBytes(corrupt, &error).has_value());
  EXPECT_TRUE(Contains(error, "(Index)") && Contains(error, "node entries disagree")) << error;
  MapReader reader;
  ASSERT_TRUE(reader.Open(std::make_unique<std::istringstream>(corrupt), kName, &error));
  EXPECT_FALSE(reader.LoadNode(index.nodes(3).node_id(), &error).has_value());
  EXPECT_TRUE(Contains(error, "disagrees with the index")) << error;
}

TEST(MapIo, WriteIntoADirectoryTargetFailsCleanly) {
  testing::TempDir dir;
  const fs::path target = dir.path() / "map.emloc";
  fs::create_directory(target);
  { std::ofstream(target / "keep.txt") << "keep"; }
  std::string error;
  EXPECT_FALSE(WriteMap(TestMap(), target, &error));
  EXPECT_TRUE(Contains(error, "directory")) << error;
  EXPECT_TRUE(fs::is_directory(target));
  EXPECT_EQ(ReadFileBytes(target / "keep.txt"), "keep");
  EXPECT_EQ(Listing(dir.path()), std::vector<fs::path>{"map.emloc"});
}

TEST(MapIo, WriteFailureLeavesTheOldFileIntact) {
  testing::TempDir dir;
  const fs::path path = dir.path() / "map.emloc";
  Map old_map = TestMap();
  std::string error;
  ASSERT_TRUE(WriteMap(old_map, path, &error)) << error;
  const std::string old_bytes = ReadFileBytes(path);

  // An invalid map is refused before anything is written.
  Map invalid = TestMap();
  invalid.nodes[0].visible_point_ids.push_back(123456789);
  EXPECT_FALSE(WriteMap(invalid, path, &error));
  EXPECT_TRUE(Contains(error, "visible point 123456789")) << error;
  EXPECT_EQ(ReadFileBytes(path), old_bytes);
  EXPECT_EQ(Listing(dir.path()), std::vector<fs::path>{"map.emloc"});

  // A failure in the middle of a streamed write (counts wrong at Finish) removes the temporary.
  MapWriter writer;
  MapHeaderData header = HeaderDataOf(old_map);
  header.num_points += 1;
  ASSERT_TRUE(writer.Open(path, header, MapWriteOptions{}, &error)) << error;
  for (const Point& p : old_map.points) ASSERT_TRUE(writer.AddPoint(p, &error)) << error;
  EXPECT_EQ(Listing(dir.path()).size(), 2u);  // the map and the temporary
  for (const Node& n : old_map.nodes) ASSERT_TRUE(writer.AddNode(n, &error)) << error;
  EXPECT_FALSE(writer.Finish(&error));
  EXPECT_TRUE(Contains(error, "counts differ")) << error;
  EXPECT_EQ(ReadFileBytes(path), old_bytes);
  EXPECT_EQ(Listing(dir.path()), std::vector<fs::path>{"map.emloc"});

  // An abandoned writer cleans up too.
  {
    MapWriter abandoned;
    ASSERT_TRUE(abandoned.Open(path, header, MapWriteOptions{}, &error)) << error;
    ASSERT_TRUE(abandoned.AddPoint(old_map.points[0], &error));
  }
  EXPECT_EQ(Listing(dir.path()), std::vector<fs::path>{"map.emloc"});

  // A missing directory.
  EXPECT_FALSE(WriteMap(old_map, dir.path() / "no" / "such" / "map.emloc", &error));
  EXPECT_TRUE(Contains(error, "cannot create temporary file")) << error;

  // A successful write replaces the old map atomically.
  Map new_map = old_map;
  new_map.metadata.provenance.command = "second write";
  ASSERT_TRUE(WriteMap(new_map, path, &error)) << error;
  EXPECT_EQ(ReadMap(path, &error)->metadata.provenance.command, "second write");
}

// Makes a directory unwritable for its scope: chmod for ordinary users; for root, whom
// permissions do not stop, the immutable attribute where the file system supports it.
class ReadOnlyDirectory {
 public:
  explicit ReadOnlyDirectory(const fs::path& dir) : dir_(dir) {
    if (::geteuid() != 0) {
      fs::permissions(dir, fs::perms::owner_read | fs::perms::owner_exec);
      active_ = chmod_ = true;
      return;
    }
    const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
    if (fd < 0) return;
    int flags = 0;
    if (::ioctl(fd, FS_IOC_GETFLAGS, &flags) == 0) {
      old_flags_ = flags;
      flags |= FS_IMMUTABLE_FL;
      active_ = ::ioctl(fd, FS_IOC_SETFLAGS, &flags) == 0;
    }
    ::close(fd);
  }
  ~ReadOnlyDirectory() { Restore(); }
  ReadOnlyDirectory(const ReadOnlyDirectory&) = delete;
  ReadOnlyDirectory& operator=(const ReadOnlyDirectory&) = delete;

  void Restore() {
    if (!active_) return;
    active_ = false;
    if (chmod_) {
      fs::permissions(dir_, fs::perms::owner_all);
      return;
    }
    const int fd = ::open(dir_.c_str(), O_RDONLY | O_DIRECTORY);
    if (fd < 0) return;
    ::ioctl(fd, FS_IOC_SETFLAGS, &old_flags_);
    ::close(fd);
  }
  bool active() const { return active_; }

 private:
  fs::path dir_;
  bool active_ = false;
  bool chmod_ = false;
  int old_flags_ = 0;
};

TEST(MapIo, WriteIntoAReadOnlyDirectoryFails) {
  testing::TempDir dir;
  const fs::path path = dir.path() / "map.emloc";
  std::string error;
  ASSERT_TRUE(WriteMap(TestMap(), path, &error)) << error;
  const std::string old_bytes = ReadFileBytes(path);
  {
    ReadOnlyDirectory read_only(dir.path());
    if (!read_only.active()) GTEST_SKIP() << "cannot make a directory read-only here";
    Map other = TestMap();
    other.metadata.provenance.command = "must not land";
    EXPECT_FALSE(WriteMap(other, path, &error));
    EXPECT_TRUE(Contains(error, "cannot create temporary file")) << error;
  }
  EXPECT_EQ(ReadFileBytes(path), old_bytes);
  EXPECT_EQ(Listing(dir.path()), std::vector<fs::path>{"map.emloc"});
}

TEST(MapIo, FailingStreamReportsAnError) {
  std::ostringstream out;
  out.setstate(std::ios::badbit);
  std::string error;
  EXPECT_FALSE(WriteMap(TestMap(), out, &error));
  EXPECT_TRUE(Contains(error, "write failed")) << error;
}

TEST(MapWriter, EnforcesOrderAndIncreasingIds) {
  const Map map = TestMap();
  std::ostringstream out;
  MapWriter writer;
  std::string error;
  ASSERT_TRUE(writer.Open(&out, HeaderDataOf(map), SmallBlocks(), &error)) << error;
  ASSERT_TRUE(writer.AddPoint(map.points[5], &error));
  EXPECT_FALSE(writer.AddPoint(map.points[5], &error));
  EXPECT_TRUE(Contains(error, "ids must increase")) << error;
  ASSERT_TRUE(writer.AddPoint(map.points[6], &error));
  Node node = map.nodes[0];
  node.visible_point_ids = {5, 6};
  ASSERT_TRUE(writer.AddNode(node, &error)) << error;
  EXPECT_FALSE(writer.AddPoint(map.points[7], &error));
  EXPECT_TRUE(Contains(error, "out of order")) << error;
  node.node_id = 1;
  node.visible_point_ids = {7};
  EXPECT_FALSE(writer.AddNode(node, &error));
  EXPECT_TRUE(Contains(error, "visible point 7 does not exist")) << error;
  MapWriteOptions bad;
  bad.points_per_block = 70000;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_TRUE(Contains(error, "points_per_block")) << error;
}

TEST(MapReader, LazyNodeShardEqualsFullRead) {
  testing::TempDir dir;
  const Map map = TestMap();
  const fs::path path = dir.path() / "map.emloc";
  std::string error;
  ASSERT_TRUE(WriteMap(map, path, &error, SmallBlocks())) << error;

  MapReader reader;
  ASSERT_TRUE(reader.Open(path, &error)) << error;
  EXPECT_TRUE(reader.metadata() == map.metadata);
  EXPECT_TRUE(reader.header().cameras == map.cameras);
  std::vector<uint32_t> ids;
  for (const Node& n : map.nodes) ids.push_back(n.node_id);
  EXPECT_EQ(reader.NodeIds(), ids);

  const MapSummary lazy = reader.Summary();
  const MapSummary full = Summarize(map);
  EXPECT_EQ(lazy.num_nodes, full.num_nodes);
  EXPECT_EQ(lazy.num_points, full.num_points);
  EXPECT_EQ(lazy.num_edges, full.num_edges);
  EXPECT_EQ(lazy.num_traces, full.num_traces);
  EXPECT_EQ(lazy.num_models, full.num_models);
  EXPECT_EQ(lazy.num_fingerprints, full.num_fingerprints);
  EXPECT_EQ(lazy.scale_source, ScaleSource::kPdr);
  EXPECT_DOUBLE_EQ(lazy.mean_visible_points_per_node, full.mean_visible_points_per_node);
  EXPECT_EQ(lazy.num_bytes, fs::file_size(path));

  for (const Node& node : map.nodes) {
    const std::optional<NodeShard> shard = reader.LoadNodeShard(node.node_id, &error);
    ASSERT_TRUE(shard.has_value()) << error;
    EXPECT_TRUE(shard->node == node);
    ASSERT_EQ(shard->points.size(), node.visible_point_ids.size());
    for (size_t i = 0; i < shard->points.size(); ++i) {
      EXPECT_TRUE(shard->points[i] == map.points.at(node.visible_point_ids[i]));
    }
    // The shard survives the trip through bytes (what the map server ships).
    const std::optional<NodeShard> parsed = ParseNodeShard(SerializeNodeShard(*shard), &error);
    ASSERT_TRUE(parsed.has_value()) << error;
    EXPECT_TRUE(*parsed == *shard);
  }
  const auto some = reader.LoadPoints({2599, 0, 1500, 499, 500}, &error);
  ASSERT_TRUE(some.has_value()) << error;
  EXPECT_TRUE((*some)[0] == map.points[2599]);
  EXPECT_TRUE((*some)[1] == map.points[0]);
  EXPECT_TRUE((*some)[3] == map.points[499]);
  EXPECT_TRUE((*some)[4] == map.points[500]);
  const auto edges = reader.LoadEdges(&error);
  ASSERT_TRUE(edges.has_value()) << error;
  EXPECT_TRUE(*edges == map.edges);
  const auto fingerprints = reader.LoadFingerprints(&error);
  ASSERT_TRUE(fingerprints.has_value()) << error;
  EXPECT_TRUE(*fingerprints == map.fingerprints);

  EXPECT_FALSE(reader.LoadNode(9999, &error).has_value());
  EXPECT_TRUE(Contains(error, "node 9999 is not in the map")) << error;
  EXPECT_FALSE(reader.LoadPoints({2600}, &error).has_value());
  EXPECT_TRUE(Contains(error, "point 2600 is not in the map")) << error;
}

TEST(NodeShard, ParseRejectsBadBytes) {
  const Map map = TestMap();
  NodeShard shard;
  shard.node = map.nodes[3];
  for (uint32_t id : shard.node.visible_point_ids) shard.points.push_back(map.points.at(id));
  const std::string bytes = SerializeNodeShard(shard);
  std::string error;
  EXPECT_FALSE(ParseNodeShard(std::string(100, '\xff'), &error).has_value());
  EXPECT_TRUE(Contains(error, "protobuf parse failure")) << error;
  EXPECT_FALSE(ParseNodeShard(bytes.substr(0, bytes.size() / 2), &error).has_value());
  NodeShard missing = shard;
  missing.points.pop_back();
  EXPECT_FALSE(ParseNodeShard(SerializeNodeShard(missing), &error).has_value());
  EXPECT_TRUE(Contains(error, "missing from the shard")) << error;
  proto::NodeShard message;
  ASSERT_TRUE(message.ParseFromString(bytes));
  message.mutable_points()->mutable_descriptors()->pop_back();
  EXPECT_FALSE(ParseNodeShard(message.SerializeAsString(), &error).has_value());
  EXPECT_TRUE(Contains(error, "descriptor")) << error;
  message.ParseFromString(bytes);
  message.set_format_version(9);
  EXPECT_FALSE(ParseNodeShard(message.SerializeAsString(), &error).has_value());
  EXPECT_TRUE(Contains(error, "format version 9")) << error;
}

}  // namespace
}  // namespace emloc::core
