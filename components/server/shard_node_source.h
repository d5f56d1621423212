#pragma once

// A matcher::NodeSource over a map file's node shards: the file is opened with core::MapReader
// (header, index and footer only), and a node's visible points are read when the matcher needs
// them (MapReader::LoadNodeShard: the node chunk and the point blocks holding its points, each
// CRC-checked). The points are handed to the matcher, which keeps its own per-node index in its
// LRU cache (matcher::NodeMatcherOptions::cache_nodes / cache_bytes), so a node is read again only
// after it was evicted; nothing of the visual map stays resident here but the reader's index.
//
// Failure model: a shard that cannot be read (a corrupt chunk, a truncated file, a point the
// node names but the file lacks) makes VisitPoints return false with the reader's one-line error,
// "node 12: map.emloc: chunk 40 (PointBlock) at byte 1234: CRC mismatch ..."; the MatchService
// turns it into a failed answer. Nothing is cached for it.
//
// Not thread-safe (one file position): one source per NodeMatcher, one matcher per thread.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <unordered_set>

#include "components/core/map_io.h"
#include "components/matcher/node_matcher.h"

namespace emloc::server {

struct ShardSourceStats {
  uint64_t loads = 0;     // shards read (node chunk + its points)
  uint64_t failures = 0;  // shards that could not be read
  uint64_t points = 0;    // points handed to the matcher
};

class ShardNodeSource : public matcher::NodeSource {
 public:
  // Opens `path`: nullptr with a one-line *error when the file cannot be opened (a missing file,
  // a bad header, index or footer; core::MapReader::Open).
  static std::unique_ptr<ShardNodeSource> Open(const std::filesystem::path& path, std::string* error);
  // Over an open reader. Throws std::invalid_argument when it is not open.
  explicit ShardNodeSource(core::MapReader reader);

  bool HasNode(uint32_t node_id) const override { return node_ids_.count(node_id) > 0; }
  bool VisitPoints(uint32_t node_id, const PointsVisitor& visit, std::string* error) override;

  const core::MapReader& reader() const { return reader_; }
  const ShardSourceStats& stats() const { return stats_; }

 private:
  core::MapReader reader_;
  std::unordered_set<uint32_t> node_ids_;
  ShardSourceStats stats_;
};

}  // namespace emloc::server
