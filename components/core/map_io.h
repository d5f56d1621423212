#pragma once

// Reading and writing EM-LOC map files. The byte layout is in map_format.h and
// idl/map/README.md: magic "EMLOCMAP", u32 version, then CRC-checked chunks (Header, PointBlocks,
// one chunk per Node, EdgeBlocks, FingerprintBlocks, Index, Footer), so maps may exceed 2 GiB,
// nodes load lazily and one node with its points ships as a shard.
//
// Failure model: writing goes to "<path>.tmp.<pid>", is flushed and fsync'ed, then renamed over
// the target; on failure the temporary is removed and an existing target is untouched. Readers
// never throw or abort on file contents: they return nullopt/false with an error of the form
//   "map.emloc: chunk 3 (PointBlock) at byte 1234: CRC mismatch (stored 0x.., computed 0x..)"
// and never allocate more than the bytes that remain in the file.
//
// Frames and units are those of map.h.

#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "emloc/core/map.h"
#include "emloc/core/map_format.h"

namespace emloc::core {

struct MapWriteOptions {
  // Points per PointBlock chunk, 1..kMaxPointsPerBlock (65536 keeps a block near 10 MB).
  uint32_t points_per_block = kMaxPointsPerBlock;
  // Edges per EdgeBlock chunk (>= 1).
  uint32_t edges_per_block = 65536;
  // Fingerprints per FingerprintBlock chunk (>= 1).
  uint32_t fingerprints_per_block = 4096;
  // Check the map (Map::Validate, or per entity when streaming) before writing. Turn off only to
  // produce deliberately broken files, e.g. in reader tests.
  bool validate = true;
  // fsync the file and its directory before/after the rename (path targets only).
  bool sync = true;

  bool Check(std::string* error) const;
};

// Writes the whole map. The path overload is atomic (temporary + fsync + rename); the stream
// overload writes at the stream's current position. Returns false with *error on failure.
bool WriteMap(const Map& map, const std::filesystem::path& path, std::string* error,
              const MapWriteOptions& options = {});
bool WriteMap(const Map& map, std::ostream& stream, std::string* error,
              const MapWriteOptions& options = {});

// Reads and fully validates a map (every CRC, the index against the chunks, every entity and
// reference). `name` labels errors for streams. nullopt with *error on any problem.
std::optional<Map> ReadMap(const std::filesystem::path& path, std::string* error);
std::optional<Map> ReadMap(std::istream& stream, std::string* error,
                           const std::string& name = "<stream>");

// Everything of a map except its nodes, points, edges and fingerprints, plus their counts: what a
// streaming writer needs up front and what MapReader::Open loads.
struct MapHeaderData {
  MapMetadata metadata;
  std::vector<Camera> cameras;
  std::vector<Trace> traces;
  std::vector<Model> models;
  uint64_t num_nodes = 0;
  uint64_t num_points = 0;
  uint64_t num_edges = 0;
  uint64_t num_fingerprints = 0;
};

MapHeaderData HeaderDataOf(const Map& map);

// Streaming writer for maps too large to hold in memory. Entities are added in file order:
// all points (strictly increasing ids), then nodes, then edges, then fingerprints; the counts
// must match the header's. With options.validate each entity is checked on its own and against
// what came before (visible points, edge endpoints, fingerprint owners). Not thread-safe.
class MapWriter {
 public:
  MapWriter();
  ~MapWriter();  // Abort()s an unfinished write
  MapWriter(const MapWriter&) = delete;
  MapWriter& operator=(const MapWriter&) = delete;

  bool Open(const std::filesystem::path& path, const MapHeaderData& header,
            const MapWriteOptions& options, std::string* error);
  // Borrows the stream; offsets are relative to its current position.
  bool Open(std::ostream* stream, const MapHeaderData& header, const MapWriteOptions& options,
            std::string* error);

  bool AddPoint(const Point& point, std::string* error);
  bool AddNode(const Node& node, std::string* error);
  bool AddEdge(const Edge& edge, std::string* error);
  bool AddFingerprint(const Fingerprint& fingerprint, std::string* error);
  // Writes the index and footer; for a path, fsyncs and renames into place.
  bool Finish(std::string* error);
  // Drops an unfinished write (removes the temporary file).
  void Abort();

  uint64_t bytes_written() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// One node and its visible points, in node.visible_point_ids order: the unit the map server
// ships to a device.
struct NodeShard {
  Node node;
  std::vector<Point> points;
  bool operator==(const NodeShard& o) const { return node == o.node && points == o.points; }
};

// Bytes of a shard (an emloc.proto.NodeShard message), and back. Parsing validates like the map
// reader: finite values, descriptor sizes, every visible point present exactly once.
std::string SerializeNodeShard(const NodeShard& shard);
std::optional<NodeShard> ParseNodeShard(const std::string& bytes, std::string* error);

// Lazy reader: Open() reads and checks only the header, the index and the footer; nodes and points
// are read on demand, each chunk CRC-checked when loaded. Not thread-safe (one file position).
class MapReader {
 public:
  MapReader();
  ~MapReader();
  MapReader(MapReader&&) noexcept;
  MapReader& operator=(MapReader&&) noexcept;

  bool Open(const std::filesystem::path& path, std::string* error);
  // Takes ownership of a seekable stream; `name` labels errors.
  bool Open(std::unique_ptr<std::istream> stream, const std::string& name, std::string* error);

  bool is_open() const;
  const MapHeaderData& header() const;
  const MapMetadata& metadata() const { return header().metadata; }
  // In file order.
  std::vector<uint32_t> NodeIds() const;
  // Counts from the header and index, bytes = file size.
  MapSummary Summary() const;

  std::optional<Node> LoadNode(uint32_t node_id, std::string* error);
  // Points in the order of `point_ids`; fails when any id is absent.
  std::optional<std::vector<Point>> LoadPoints(const std::vector<uint32_t>& point_ids,
                                               std::string* error);
  std::optional<NodeShard> LoadNodeShard(uint32_t node_id, std::string* error);
  std::optional<std::vector<Edge>> LoadEdges(std::string* error);
  std::optional<std::vector<Fingerprint>> LoadFingerprints(std::string* error);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace emloc::core
