#include "components/server/shard_node_source.h"

#include <optional>
#include <stdexcept>
#include <utility>

namespace emloc::server {

std::unique_ptr<ShardNodeSource> ShardNodeSource::Open(const std::filesystem::path& path, std::string* error) {
  core::MapReader reader;
  if (!reader.Open(path, error)) return nullptr;
  return std::make_unique<ShardNodeSource>(std::move(reader));
}

ShardNodeSource::ShardNodeSource(core::MapReader reader) : reader_(std::move(reader)) {
  if (!reader_.is_open()) throw std::invalid_argument("ShardNodeSource: the map reader is not open");
  for (uint32_t id : reader_.NodeIds()) node_ids_.insert(id);
}

bool ShardNodeSource::VisitPoints(uint32_t node_id, const PointsVisitor& visit, std::string* error) {
  std::string why;
  const std::optional<core::NodeShard> shard = reader_.LoadNodeShard(node_id, &why);
  if (!shard) {
    ++stats_.failures;
    if (error) *error = "node " + std::to_string(node_id) + ": " + why;
    return false;
  }
  ++stats_.loads;
  // LoadNodeShard gives the points in visible_point_ids order (the in-memory source's order).
  std::vector<const core::Point*> points;
  points.reserve(shard->points.size());
  for (const core::Point& p : shard->points) points.push_back(&p);
  visit(points);
  stats_.points += points.size();
  return true;
}

}  // namespace emloc::server
