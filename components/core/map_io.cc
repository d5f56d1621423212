#include "emloc/core/map_io.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <climits>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <istream>
#include <numeric>
#include <ostream>
#include <sstream>
#include <unordered_set>

#include "emloc/core/map_proto_convert.h"
#include "idl/map/emloc_map.pb.h"

namespace emloc::core {
namespace fs = std::filesystem;

namespace {

bool Fail(std::string* error, const std::string& message) {
  if (error != nullptr) *error = message;
  return false;
}

std::string Hex32(uint32_t value) {
  char buffer[16];
  std::snprintf(buffer, sizeof(buffer), "0x%08x", value);
  return buffer;
}

// ---------------------------------------------------------------------------------------------
// Reading.

// A seekable byte range of a stream: [base, base + size).
class ByteSource {
 public:
  ByteSource(std::istream* stream, std::string name) : stream_(stream), name_(std::move(name)) {}

  // Determines the size; false when the stream is not seekable.
  bool Init(std::string* error) {
    stream_->clear();
    const std::streampos base = stream_->tellg();
    if (base == std::streampos(-1)) return Fail(error, name_ + ": stream is not seekable");
    stream_->seekg(0, std::ios::end);
    const std::streampos end = stream_->tellg();
    if (!*stream_ || end == std::streampos(-1) || end < base) {
      return Fail(error, name_ + ": stream is not seekable");
    }
    base_ = static_cast<uint64_t>(static_cast<std::streamoff>(base));
    size_ = static_cast<uint64_t>(static_cast<std::streamoff>(end - base));
    return true;
  }

  // Reads exactly n bytes at offset (caller checked offset + n <= size()).
  bool ReadAt(uint64_t offset, size_t n, std::string* out, std::string* error) {
    out->resize(n);
    if (n == 0) return true;
    stream_->clear();
    stream_->seekg(static_cast<std::streamoff>(base_ + offset), std::ios::beg);
    stream_->read(out->data(), static_cast<std::streamsize>(n));
    if (!*stream_ || static_cast<size_t>(stream_->gcount()) != n) {
      return Fail(error, name_ + ": read of " + std::to_string(n) + " bytes at byte " +
                             std::to_string(offset) + " failed: " + std::strerror(errno));
    }
    return true;
  }

  uint64_t size() const { return size_; }
  const std::string& name() const { return name_; }

 private:
  std::istream* stream_;
  std::string name_;
  uint64_t base_ = 0;
  uint64_t size_ = 0;
};

// Chunk numbers a lazy reader cannot know before it has read the index.
constexpr size_t kLastChunk = static_cast<size_t>(-1);
constexpr size_t kNextToLastChunk = static_cast<size_t>(-2);

std::string ChunkLabel(size_t chunk_index) {
  if (chunk_index == kLastChunk) return "last chunk";
  if (chunk_index == kNextToLastChunk) return "next-to-last chunk";
  return "chunk " + std::to_string(chunk_index);
}

std::string ChunkContext(const std::string& name, size_t chunk_index, uint32_t type,
                         uint64_t offset) {
  return name + ": " + ChunkLabel(chunk_index) + " (" + ChunkTypeName(type) + ") at byte " +
         std::to_string(offset) + ": ";
}

// Checks magic and version (the first 12 bytes); *version gets the file's format version.
bool ReadFileHeader(ByteSource* source, uint32_t* version, std::string* error) {
  const std::string& name = source->name();
  if (source->size() == 0) return Fail(error, name + ": empty file (0 bytes)");
  const size_t available =
      static_cast<size_t>(std::min<uint64_t>(source->size(), kMapFileHeaderSize));
  std::string bytes;
  if (!source->ReadAt(0, available, &bytes, error)) return false;
  const size_t magic_bytes = std::min(available, kMapMagic.size());
  if (bytes.compare(0, magic_bytes, kMapMagic.data(), magic_bytes) != 0) {
    return Fail(error, name + ": bad magic: not an EM-LOC map (expected \"EMLOCMAP\")");
  }
  if (available < kMapFileHeaderSize) {
    return Fail(error, name + ": truncated file header (" + std::to_string(available) + " of " +
                           std::to_string(kMapFileHeaderSize) + " bytes)");
  }
  *version = DecodeU32(bytes.data() + kMapMagic.size());
  const std::string readable = "this build reads versions " +
                               std::to_string(kMinMapFormatVersion) + " to " +
                               std::to_string(kMapFormatVersion);
  if (*version > kMapFormatVersion) {
    return Fail(error, name + ": unsupported format version " + std::to_string(*version) +
                           ": written by a newer EM-LOC build (" + readable + ")");
  }
  if (*version < kMinMapFormatVersion) {
    return Fail(error, name + ": unsupported format version " + std::to_string(*version) + " (" +
                           readable + ")");
  }
  return true;
}

// The Header chunk's metadata must carry the version of the file header.
bool CheckHeaderVersion(const MapHeaderData& header, uint32_t file_version,
                        const std::string& context, std::string* error) {
  if (header.metadata.format_version == file_version) return true;
  return Fail(error, context + "metadata format version " +
                         std::to_string(header.metadata.format_version) +
                         " differs from the file header's " + std::to_string(file_version));
}

struct RawChunk {
  ChunkHeader header;
  std::string payload;
};

// Reads the chunk at offset: header, bounds, payload, CRC. `expected_type` (0 = any) is checked
// when a lazy reader follows the index.
bool ReadChunkAt(ByteSource* source, uint64_t offset, size_t chunk_index, RawChunk* chunk,
                 std::string* error, uint32_t expected_type = 0) {
  const uint64_t size = source->size();
  if (offset > size || size - offset < kChunkHeaderSize) {
    return Fail(error, source->name() + ": " + ChunkLabel(chunk_index) + " at byte " +
                           std::to_string(offset) + ": truncated chunk header (" +
                           std::to_string(offset > size ? 0 : size - offset) + " of " +
                           std::to_string(kChunkHeaderSize) + " bytes)");
  }
  std::string bytes;
  if (!source->ReadAt(offset, kChunkHeaderSize, &bytes, error)) return false;
  chunk->header = DecodeChunkHeader(bytes.data());
  const std::string context = ChunkContext(source->name(), chunk_index, chunk->header.type, offset);
  if (expected_type != 0 && chunk->header.type != expected_type) {
    return Fail(error, context + "expected a " + ChunkTypeName(expected_type) + " chunk here");
  }
  const uint64_t remaining = size - offset - kChunkHeaderSize;
  if (chunk->header.length > remaining) {
    return Fail(error, context + "payload length " + std::to_string(chunk->header.length) +
                           " exceeds the " + std::to_string(remaining) +
                           " bytes left in the file (truncated or corrupt length)");
  }
  if (!source->ReadAt(offset + kChunkHeaderSize, static_cast<size_t>(chunk->header.length),
                      &chunk->payload, error)) {
    return false;
  }
  const uint32_t computed = Crc32(chunk->payload.data(), chunk->payload.size());
  if (computed != chunk->header.crc) {
    return Fail(error, context + "CRC mismatch (stored " + Hex32(chunk->header.crc) +
                           ", computed " + Hex32(computed) + ")");
  }
  return true;
}

template <typename Message>
bool ParsePayload(const std::string& payload, Message* message, const std::string& context,
                  std::string* error) {
  if (payload.size() > static_cast<size_t>(INT_MAX)) {
    return Fail(error, context + "payload of " + std::to_string(payload.size()) +
                           " bytes exceeds the protobuf message limit");
  }
  if (!message->ParseFromArray(payload.data(), static_cast<int>(payload.size()))) {
    return Fail(error, context + "protobuf parse failure (" + message->GetTypeName() + ")");
  }
  return true;
}

bool ParseFooter(const std::string& payload, uint64_t* index_offset, const std::string& context,
                 std::string* error) {
  if (payload.size() != kFooterPayloadSize) {
    return Fail(error, context + "footer payload is " + std::to_string(payload.size()) +
                           " bytes (expected " + std::to_string(kFooterPayloadSize) + ")");
  }
  if (payload.compare(8, kMapFooterMagic.size(), kMapFooterMagic.data(), kMapFooterMagic.size()) !=
      0) {
    return Fail(error, context + "bad footer magic (expected \"EMLOCEND\")");
  }
  *index_offset = DecodeU64(payload.data());
  return true;
}

// The index on its own: chunks contiguous from byte 12 up to the Index chunk, node and point
// block entries pointing at chunks of the right type, point ranges sorted and disjoint.
bool ValidateIndex(const proto::Index& index, uint64_t index_offset, const std::string& context,
                   std::string* error) {
  uint64_t expected_offset = kMapFileHeaderSize;
  for (int i = 0; i < index.chunks_size(); ++i) {
    const proto::ChunkEntry& entry = index.chunks(i);
    if (entry.offset() != expected_offset) {
      return Fail(error, context + "entry " + std::to_string(i) + " at byte " +
                             std::to_string(entry.offset()) + ", expected " +
                             std::to_string(expected_offset));
    }
    if (index_offset - expected_offset < kChunkHeaderSize ||
        entry.length() > index_offset - expected_offset - kChunkHeaderSize) {
      return Fail(error, context + "entry " + std::to_string(i) + " runs past the index");
    }
    expected_offset += kChunkHeaderSize + entry.length();
    if ((i == 0) != (entry.type() == static_cast<uint32_t>(ChunkType::kHeader)) ||
        entry.type() == static_cast<uint32_t>(ChunkType::kIndex) ||
        entry.type() == static_cast<uint32_t>(ChunkType::kFooter)) {
      return Fail(error, context + "entry " + std::to_string(i) + " has type " +
                             ChunkTypeName(entry.type()) + " (the Header must be first and only)");
    }
  }
  if (expected_offset != index_offset) {
    return Fail(error, context + "chunks end at byte " + std::to_string(expected_offset) +
                           " but the index starts at byte " + std::to_string(index_offset));
  }
  std::unordered_set<uint32_t> node_ids;
  for (const proto::NodeIndexEntry& n : index.nodes()) {
    if (n.chunk() >= static_cast<uint32_t>(index.chunks_size()) ||
        index.chunks(n.chunk()).type() != static_cast<uint32_t>(ChunkType::kNode)) {
      return Fail(error, context + "node " + std::to_string(n.node_id()) + " points at chunk " +
                             std::to_string(n.chunk()) + ", which is not a Node chunk");
    }
    if (!node_ids.insert(n.node_id()).second) {
      return Fail(error, context + "node " + std::to_string(n.node_id()) + " listed twice");
    }
  }
  for (int i = 0; i < index.point_blocks_size(); ++i) {
    const proto::PointBlockIndexEntry& b = index.point_blocks(i);
    if (b.chunk() >= static_cast<uint32_t>(index.chunks_size()) ||
        index.chunks(b.chunk()).type() != static_cast<uint32_t>(ChunkType::kPointBlock)) {
      return Fail(error, context + "point block " + std::to_string(i) + " points at chunk " +
                             std::to_string(b.chunk()) + ", which is not a PointBlock chunk");
    }
    if (b.num_points() == 0 || b.num_points() > kMaxPointsPerBlock ||
        b.first_point_id() > b.last_point_id() ||
        uint64_t{b.last_point_id()} - b.first_point_id() + 1 < b.num_points() ||
        (i > 0 && b.first_point_id() <= index.point_blocks(i - 1).last_point_id())) {
      return Fail(error, context + "point block " + std::to_string(i) +
                             " has an invalid or overlapping id range");
    }
  }
  return true;
}

// Index and header entity counts agree.
bool CheckCounts(const MapHeaderData& header, const proto::Index& index, const std::string& context,
                 std::string* error) {
  uint64_t num_points = 0;
  for (const proto::PointBlockIndexEntry& b : index.point_blocks()) num_points += b.num_points();
  if (header.num_nodes != static_cast<uint64_t>(index.nodes_size())) {
    return Fail(error, context + "header counts " + std::to_string(header.num_nodes) +
                           " nodes, index lists " + std::to_string(index.nodes_size()));
  }
  if (header.num_points != num_points) {
    return Fail(error, context + "header counts " + std::to_string(header.num_points) +
                           " points, index lists " + std::to_string(num_points));
  }
  return true;
}

// Where an entity came from, for error messages after the whole file is read.
struct Origin {
  size_t chunk_index;
  uint32_t type;
  uint64_t offset;
};

std::optional<Map> ReadMapFromSource(ByteSource* source, std::string* error) {
  const std::string& name = source->name();
  uint32_t file_version = 0;
  if (!ReadFileHeader(source, &file_version, error)) return std::nullopt;

  Map map;
  MapHeaderData header;
  bool have_header = false;
  std::optional<proto::Index> index;
  uint64_t index_offset = 0;
  std::vector<proto::ChunkEntry> seen;  // every chunk before the Index
  std::vector<Origin> node_origins, edge_origins, fingerprint_origins;
  std::vector<proto::PointBlockIndexEntry> point_blocks_seen;
  std::vector<proto::NodeIndexEntry> nodes_seen;
  bool have_footer = false;

  uint64_t offset = kMapFileHeaderSize;
  for (size_t chunk_index = 0; !have_footer; ++chunk_index) {
    if (offset == source->size()) {
      return Fail(error, name + ": truncated: file ends at byte " + std::to_string(offset) +
                             " after " + std::to_string(chunk_index) +
                             " chunks, before the footer"),
             std::nullopt;
    }
    RawChunk chunk;
    if (!ReadChunkAt(source, offset, chunk_index, &chunk, error)) return std::nullopt;
    const uint32_t type = chunk.header.type;
    const std::string context = ChunkContext(name, chunk_index, type, offset);
    if (chunk_index == 0 && type != static_cast<uint32_t>(ChunkType::kHeader)) {
      return Fail(error, context + "the first chunk must be the Header"), std::nullopt;
    }
    if (index.has_value() && type != static_cast<uint32_t>(ChunkType::kFooter)) {
      return Fail(error, context + "only the Footer may follow the Index"), std::nullopt;
    }
    std::string reason;
    switch (static_cast<ChunkType>(type)) {
      case ChunkType::kHeader: {
        if (have_header) return Fail(error, context + "second Header chunk"), std::nullopt;
        proto::Header message;
        if (!ParsePayload(chunk.payload, &message, context, error)) return std::nullopt;
        if (!FromProto(message, &header, &reason) || !ValidateHeader(header, &reason)) {
          return Fail(error, context + reason), std::nullopt;
        }
        if (!CheckHeaderVersion(header, file_version, context, error)) return std::nullopt;
        map.metadata = header.metadata;
        map.cameras = header.cameras;
        map.traces = header.traces;
        map.models = header.models;
        // Reserve only what the file can hold (>= 128 bytes per point), whatever the count claims.
        map.points.reserve(std::min(header.num_points, source->size() / kSiftDescriptorSize));
        have_header = true;
        break;
      }
      case ChunkType::kNode: {
        proto::Node message;
        if (!ParsePayload(chunk.payload, &message, context, error)) return std::nullopt;
        Node node = FromProto(message);
        if (!ValidateNodeLocal(node, &reason)) return Fail(error, context + reason), std::nullopt;
        proto::NodeIndexEntry entry;
        entry.set_node_id(node.node_id);
        entry.set_chunk(static_cast<uint32_t>(chunk_index));
        entry.set_num_visible_points(static_cast<uint32_t>(node.visible_point_ids.size()));
        nodes_seen.push_back(entry);
        node_origins.push_back({chunk_index, type, offset});
        map.nodes.push_back(std::move(node));
        break;
      }
      case ChunkType::kPointBlock: {
        proto::PointBlock message;
        if (!ParsePayload(chunk.payload, &message, context, error)) return std::nullopt;
        if (!CheckPointBlock(message, &reason)) return Fail(error, context + reason), std::nullopt;
        const size_t n = message.point_ids_size();
        if (n == 0) return Fail(error, context + "empty point block"), std::nullopt;
        if (!map.points.empty() && message.point_ids(0) <= map.points.back().point_id) {
          return Fail(error, context + "point ids not increasing across blocks"), std::nullopt;
        }
        for (size_t i = 0; i < n; ++i) {
          Point point = PointFromBlock(message, i);
          if (!ValidatePointLocal(point, &reason)) {
            return Fail(error, context + reason), std::nullopt;
          }
          map.points.push_back(std::move(point));
        }
        proto::PointBlockIndexEntry entry;
        entry.set_chunk(static_cast<uint32_t>(chunk_index));
        entry.set_first_point_id(message.point_ids(0));
        entry.set_last_point_id(message.point_ids(static_cast<int>(n) - 1));
        entry.set_num_points(static_cast<uint32_t>(n));
        point_blocks_seen.push_back(entry);
        break;
      }
      case ChunkType::kEdgeBlock: {
        proto::EdgeBlock message;
        if (!ParsePayload(chunk.payload, &message, context, error)) return std::nullopt;
        for (const proto::Edge& pe : message.edges()) {
          Edge edge;
          if (!FromProto(pe, &edge, &reason) || !ValidateEdgeLocal(edge, &reason)) {
            return Fail(error, context + reason), std::nullopt;
          }
          edge_origins.push_back({chunk_index, type, offset});
          map.edges.push_back(std::move(edge));
        }
        break;
      }
      case ChunkType::kFingerprintBlock: {
        proto::FingerprintBlock message;
        if (!ParsePayload(chunk.payload, &message, context, error)) return std::nullopt;
        for (const proto::Fingerprint& pf : message.fingerprints()) {
          Fingerprint fingerprint;
          if (!FromProto(pf, &fingerprint, &reason) ||
              !ValidateFingerprintLocal(fingerprint, &reason)) {
            return Fail(error, context + reason), std::nullopt;
          }
          fingerprint_origins.push_back({chunk_index, type, offset});
          map.fingerprints.push_back(std::move(fingerprint));
        }
        break;
      }
      case ChunkType::kIndex: {
        index.emplace();
        if (!ParsePayload(chunk.payload, &*index, context, error)) return std::nullopt;
        if (!ValidateIndex(*index, offset, context, error)) return std::nullopt;
        index_offset = offset;
        break;
      }
      case ChunkType::kFooter: {
        uint64_t footer_index_offset = 0;
        if (!ParseFooter(chunk.payload, &footer_index_offset, context, error)) return std::nullopt;
        if (!index.has_value() || footer_index_offset != index_offset) {
          return Fail(error, context + "footer points at byte " +
                                 std::to_string(footer_index_offset) +
                                 ", which is not the Index chunk"),
                 std::nullopt;
        }
        if (offset + kFooterChunkSize != source->size()) {
          return Fail(error, context + std::to_string(source->size() - offset - kFooterChunkSize) +
                                 " unexpected bytes after the footer"),
                 std::nullopt;
        }
        have_footer = true;
        break;
      }
      default:
        // A chunk type from a newer writer: its CRC is valid, skip it.
        break;
    }
    if (!index.has_value()) {
      proto::ChunkEntry entry;
      entry.set_type(type);
      entry.set_offset(offset);
      entry.set_length(chunk.header.length);
      seen.push_back(entry);
    }
    offset += kChunkHeaderSize + chunk.header.length;
  }

  // The index must describe exactly the chunks that were read.
  const std::string index_context =
      ChunkContext(name, seen.size(), static_cast<uint32_t>(ChunkType::kIndex), index_offset);
  if (static_cast<size_t>(index->chunks_size()) != seen.size()) {
    return Fail(error, index_context + "lists " + std::to_string(index->chunks_size()) +
                           " chunks, the file has " + std::to_string(seen.size())),
           std::nullopt;
  }
  for (size_t i = 0; i < seen.size(); ++i) {
    const proto::ChunkEntry& e = index->chunks(static_cast<int>(i));
    if (e.type() != seen[i].type() || e.offset() != seen[i].offset() ||
        e.length() != seen[i].length()) {
      return Fail(error, index_context + "entry " + std::to_string(i) +
                             " disagrees with the chunk at byte " +
                             std::to_string(seen[i].offset())),
             std::nullopt;
    }
  }
  auto same_nodes = [&]() {
    if (static_cast<size_t>(index->nodes_size()) != nodes_seen.size()) return false;
    for (size_t i = 0; i < nodes_seen.size(); ++i) {
      const proto::NodeIndexEntry& e = index->nodes(static_cast<int>(i));
      if (e.node_id() != nodes_seen[i].node_id() || e.chunk() != nodes_seen[i].chunk() ||
          e.num_visible_points() != nodes_seen[i].num_visible_points()) {
        return false;
      }
    }
    return true;
  };
  auto same_blocks = [&]() {
    if (static_cast<size_t>(index->point_blocks_size()) != point_blocks_seen.size()) return false;
    for (size_t i = 0; i < point_blocks_seen.size(); ++i) {
      const proto::PointBlockIndexEntry& e = index->point_blocks(static_cast<int>(i));
      const proto::PointBlockIndexEntry& s = point_blocks_seen[i];
      if (e.chunk() != s.chunk() || e.first_point_id() != s.first_point_id() ||
          e.last_point_id() != s.last_point_id() || e.num_points() != s.num_points()) {
        return false;
      }
    }
    return true;
  };
  if (!same_nodes()) {
    return Fail(error, index_context + "node entries disagree with the Node chunks"), std::nullopt;
  }
  if (!same_blocks()) {
    return Fail(error, index_context + "point block entries disagree with the PointBlock chunks"),
           std::nullopt;
  }
  const std::string header_context =
      ChunkContext(name, 0, static_cast<uint32_t>(ChunkType::kHeader), kMapFileHeaderSize);
  if (header.num_nodes != map.nodes.size() || header.num_points != map.points.size() ||
      header.num_edges != map.edges.size() || header.num_fingerprints != map.fingerprints.size()) {
    return Fail(error, header_context + "entity counts (" + std::to_string(header.num_nodes) +
                           " nodes, " + std::to_string(header.num_points) + " points, " +
                           std::to_string(header.num_edges) + " edges, " +
                           std::to_string(header.num_fingerprints) +
                           " fingerprints) disagree with the chunks (" +
                           std::to_string(map.nodes.size()) + ", " +
                           std::to_string(map.points.size()) + ", " +
                           std::to_string(map.edges.size()) + ", " +
                           std::to_string(map.fingerprints.size()) + ")"),
           std::nullopt;
  }

  // References, reported with the chunk that holds the referring entity.
  std::string reason;
  const MapLookup lookup(map);
  for (size_t i = 0; i < map.nodes.size(); ++i) {
    if (!ValidateNodeReferences(map.nodes[i], lookup, &reason)) {
      const Origin& o = node_origins[i];
      return Fail(error, ChunkContext(name, o.chunk_index, o.type, o.offset) + reason),
             std::nullopt;
    }
  }
  for (size_t i = 0; i < map.edges.size(); ++i) {
    if (!ValidateEdgeReferences(map.edges[i], lookup, &reason)) {
      const Origin& o = edge_origins[i];
      return Fail(error, ChunkContext(name, o.chunk_index, o.type, o.offset) + reason),
             std::nullopt;
    }
  }
  for (size_t i = 0; i < map.fingerprints.size(); ++i) {
    if (!ValidateFingerprintReferences(map.fingerprints[i], lookup, &reason)) {
      const Origin& o = fingerprint_origins[i];
      return Fail(error, ChunkContext(name, o.chunk_index, o.type, o.offset) + reason),
             std::nullopt;
    }
  }
  // Whatever is left (duplicate ids across chunks, ...).
  if (!map.Validate(lookup, &reason)) {
    return Fail(error, name + ": invalid map: " + reason), std::nullopt;
  }
  return map;
}

// ---------------------------------------------------------------------------------------------
// Writing.

bool SyncPath(const fs::path& path, bool directory, std::string* error) {
  const int fd = ::open(path.c_str(), directory ? (O_RDONLY | O_DIRECTORY) : O_RDONLY);
  if (fd < 0)
    return Fail(error, path.string() + ": open for fsync failed: " + std::strerror(errno));
  const int rc = ::fsync(fd);
  const int saved = errno;
  ::close(fd);
  if (rc != 0) return Fail(error, path.string() + ": fsync failed: " + std::strerror(saved));
  return true;
}

}  // namespace

bool MapWriteOptions::Check(std::string* error) const {
  if (points_per_block == 0 || points_per_block > kMaxPointsPerBlock) {
    return Fail(error, "MapWriteOptions: points_per_block must be in [1, " +
                           std::to_string(kMaxPointsPerBlock) + "], got " +
                           std::to_string(points_per_block));
  }
  if (edges_per_block == 0) return Fail(error, "MapWriteOptions: edges_per_block must be >= 1");
  if (fingerprints_per_block == 0) {
    return Fail(error, "MapWriteOptions: fingerprints_per_block must be >= 1");
  }
  return true;
}

MapHeaderData HeaderDataOf(const Map& map) {
  MapHeaderData h;
  h.metadata = map.metadata;
  h.cameras = map.cameras;
  h.traces = map.traces;
  h.models = map.models;
  h.num_nodes = map.nodes.size();
  h.num_points = map.points.size();
  h.num_edges = map.edges.size();
  h.num_fingerprints = map.fingerprints.size();
  return h;
}

struct MapWriter::Impl {
  enum class Stage { kClosed, kPoints, kNodes, kEdges, kFingerprints, kFinished };

  Stage stage = Stage::kClosed;
  MapWriteOptions options;
  MapHeaderData header;
  std::unique_ptr<MapLookup> header_lookup;
  Map header_shell;  // cameras/traces/models for reference checks

  std::ofstream file;
  std::ostream* out = nullptr;
  fs::path target, temporary;  // empty for streams
  std::string name;
  uint64_t offset = 0;

  proto::Index index;
  proto::PointBlock point_block;
  proto::EdgeBlock edge_block;
  proto::FingerprintBlock fingerprint_block;
  std::string buffer;

  std::vector<uint32_t> point_ids;  // strictly increasing, for visible point checks
  std::unordered_set<uint32_t> node_ids, edge_ids;
  std::unordered_set<uint64_t> fingerprint_owners;
  uint64_t num_nodes = 0, num_points = 0, num_edges = 0, num_fingerprints = 0;

  bool WriteBytes(std::string_view bytes, std::string* error) {
    out->write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    if (!*out) return Fail(error, name + ": write failed: " + std::strerror(errno));
    offset += bytes.size();
    return true;
  }

  bool WriteChunk(ChunkType type, const google::protobuf::MessageLite& message,
                  std::string* error) {
    buffer.clear();
    if (!message.SerializeToString(&buffer)) {
      return Fail(error, name + ": cannot serialise a " + ChunkTypeName(uint32_t(type)) + " chunk");
    }
    return WriteRawChunk(static_cast<uint32_t>(type), buffer, error);
  }

  bool WriteRawChunk(uint32_t type, std::string_view payload, std::string* error) {
    const uint64_t chunk_offset = offset;
    if (!WriteBytes(EncodeChunkHeader(type, payload), error) || !WriteBytes(payload, error)) {
      return false;
    }
    if (type != static_cast<uint32_t>(ChunkType::kIndex) &&
        type != static_cast<uint32_t>(ChunkType::kFooter)) {
      proto::ChunkEntry* entry = index.add_chunks();
      entry->set_type(type);
      entry->set_offset(chunk_offset);
      entry->set_length(payload.size());
    }
    return true;
  }

  bool FlushPoints(std::string* error) {
    if (point_block.point_ids_size() == 0) return true;
    proto::PointBlockIndexEntry* entry = index.add_point_blocks();
    entry->set_chunk(static_cast<uint32_t>(index.chunks_size()));
    entry->set_first_point_id(point_block.point_ids(0));
    entry->set_last_point_id(point_block.point_ids(point_block.point_ids_size() - 1));
    entry->set_num_points(static_cast<uint32_t>(point_block.point_ids_size()));
    if (!WriteChunk(ChunkType::kPointBlock, point_block, error)) return false;
    point_block.Clear();
    return true;
  }

  bool FlushEdges(std::string* error) {
    if (edge_block.edges_size() == 0) return true;
    if (!WriteChunk(ChunkType::kEdgeBlock, edge_block, error)) return false;
    edge_block.Clear();
    return true;
  }

  bool FlushFingerprints(std::string* error) {
    if (fingerprint_block.fingerprints_size() == 0) return true;
    if (!WriteChunk(ChunkType::kFingerprintBlock, fingerprint_block, error)) return false;
    fingerprint_block.Clear();
    return true;
  }

  // Moves the stage forward (never back), flushing the blocks of the stages left behind.
  bool Advance(Stage to, const char* what, std::string* error) {
    if (stage == Stage::kClosed || stage == Stage::kFinished) {
      return Fail(error, name + ": MapWriter is not open");
    }
    if (to < stage) {
      return Fail(error, name + ": " + what +
                             " added out of order (points, then nodes, edges, fingerprints)");
    }
    if (stage == Stage::kPoints && to > Stage::kPoints && !FlushPoints(error)) return false;
    if (stage <= Stage::kEdges && to > Stage::kEdges && !FlushEdges(error)) return false;
    stage = to;
    return true;
  }

  bool Begin(const MapHeaderData& h, const MapWriteOptions& o, std::string* error) {
    if (!o.Check(error)) return false;
    options = o;
    header = h;
    header.metadata.format_version = kMapFormatVersion;
    std::string reason;
    if (options.validate && !ValidateHeader(header, &reason)) {
      return Fail(error, name + ": invalid map: " + reason);
    }
    header_shell.cameras = header.cameras;
    header_shell.traces = header.traces;
    header_shell.models = header.models;
    header_lookup = std::make_unique<MapLookup>(header_shell);
    stage = Stage::kPoints;
    proto::Header message;
    ToProto(header, &message);
    return WriteBytes(EncodeFileHeader(kMapFormatVersion), error) &&
           WriteChunk(ChunkType::kHeader, message, error);
  }

  void RemoveTemporary() {
    if (file.is_open()) file.close();
    if (!temporary.empty()) {
      std::error_code ec;
      fs::remove(temporary, ec);
      temporary.clear();
    }
  }
};

MapWriter::MapWriter() : impl_(std::make_unique<Impl>()) {}
MapWriter::~MapWriter() { Abort(); }

bool MapWriter::Open(const fs::path& path, const MapHeaderData& header,
                     const MapWriteOptions& options, std::string* error) {
  Abort();
  impl_ = std::make_unique<Impl>();
  Impl& w = *impl_;
  w.name = path.string();
  std::error_code ec;
  if (fs::is_directory(path, ec)) return Fail(error, w.name + ": target is a directory");
  w.target = path;
  w.temporary = path;
  w.temporary += ".tmp." + std::to_string(::getpid());
  w.file.open(w.temporary, std::ios::binary | std::ios::trunc);
  if (!w.file.is_open()) {
    const std::string reason = std::strerror(errno);
    w.temporary.clear();  // nothing was created
    return Fail(error, w.name + ": cannot create temporary file: " + reason);
  }
  w.out = &w.file;
  if (!w.Begin(header, options, error)) {
    Abort();
    return false;
  }
  return true;
}

bool MapWriter::Open(std::ostream* stream, const MapHeaderData& header,
                     const MapWriteOptions& options, std::string* error) {
  Abort();
  impl_ = std::make_unique<Impl>();
  impl_->name = "<stream>";
  impl_->out = stream;
  if (!impl_->Begin(header, options, error)) {
    Abort();
    return false;
  }
  return true;
}

bool MapWriter::AddPoint(const Point& point, std::string* error) {
  Impl& w = *impl_;
  if (!w.Advance(Impl::Stage::kPoints, "point", error)) return false;
  std::string reason;
  if (w.options.validate && !ValidatePointLocal(point, &reason)) {
    return Fail(error, w.name + ": invalid map: " + reason);
  }
  if (!w.point_ids.empty() && point.point_id <= w.point_ids.back()) {
    return Fail(error, w.name + ": point " + std::to_string(point.point_id) +
                           " added after point " + std::to_string(w.point_ids.back()) +
                           " (ids must increase)");
  }
  w.point_ids.push_back(point.point_id);
  AppendToBlock(point, &w.point_block);
  ++w.num_points;
  if (static_cast<uint32_t>(w.point_block.point_ids_size()) >= w.options.points_per_block) {
    return w.FlushPoints(error);
  }
  return true;
}

bool MapWriter::AddNode(const Node& node, std::string* error) {
  Impl& w = *impl_;
  if (!w.Advance(Impl::Stage::kNodes, "node", error)) return false;
  std::string reason;
  if (w.options.validate) {
    if (!ValidateNodeLocal(node, &reason)) return Fail(error, w.name + ": invalid map: " + reason);
    if (w.header_lookup->traces.count(node.trace_id) == 0 ||
        w.header_lookup->cameras.count(node.camera_id) == 0 ||
        w.header_lookup->models.count(node.model_id) == 0) {
      return Fail(error, w.name + ": invalid map: node " + std::to_string(node.node_id) +
                             " references a trace, camera or model not in the header");
    }
    for (uint32_t id : node.visible_point_ids) {
      if (!std::binary_search(w.point_ids.begin(), w.point_ids.end(), id)) {
        return Fail(error, w.name + ": invalid map: node " + std::to_string(node.node_id) +
                               ": visible point " + std::to_string(id) + " does not exist");
      }
    }
    if (w.node_ids.count(node.node_id) != 0) {
      return Fail(error,
                  w.name + ": invalid map: duplicate node id " + std::to_string(node.node_id));
    }
  }
  w.node_ids.insert(node.node_id);
  proto::NodeIndexEntry* entry = w.index.add_nodes();
  entry->set_node_id(node.node_id);
  entry->set_chunk(static_cast<uint32_t>(w.index.chunks_size()));
  entry->set_num_visible_points(static_cast<uint32_t>(node.visible_point_ids.size()));
  proto::Node message;
  ToProto(node, &message);
  ++w.num_nodes;
  return w.WriteChunk(ChunkType::kNode, message, error);
}

bool MapWriter::AddEdge(const Edge& edge, std::string* error) {
  Impl& w = *impl_;
  if (!w.Advance(Impl::Stage::kEdges, "edge", error)) return false;
  std::string reason;
  if (w.options.validate) {
    if (!ValidateEdgeLocal(edge, &reason)) return Fail(error, w.name + ": invalid map: " + reason);
    if (w.node_ids.count(edge.from_node_id) == 0 || w.node_ids.count(edge.to_node_id) == 0 ||
        edge.from_node_id == edge.to_node_id) {
      return Fail(error, w.name + ": invalid map: edge " + std::to_string(edge.edge_id) +
                             " does not connect two distinct existing nodes");
    }
    if (w.edge_ids.count(edge.edge_id) != 0) {
      return Fail(error,
                  w.name + ": invalid map: duplicate edge id " + std::to_string(edge.edge_id));
    }
  }
  w.edge_ids.insert(edge.edge_id);
  ToProto(edge, w.edge_block.add_edges());
  ++w.num_edges;
  if (static_cast<uint32_t>(w.edge_block.edges_size()) >= w.options.edges_per_block) {
    return w.FlushEdges(error);
  }
  return true;
}

bool MapWriter::AddFingerprint(const Fingerprint& fingerprint, std::string* error) {
  Impl& w = *impl_;
  if (!w.Advance(Impl::Stage::kFingerprints, "fingerprint", error)) return false;
  std::string reason;
  if (w.options.validate) {
    if (!ValidateFingerprintLocal(fingerprint, &reason)) {
      return Fail(error, w.name + ": invalid map: " + reason);
    }
    const auto& owners = fingerprint.owner == FingerprintOwner::kNode ? w.node_ids : w.edge_ids;
    if (owners.count(fingerprint.owner_id) == 0) {
      return Fail(error, w.name + ": invalid map: fingerprint owner " +
                             std::to_string(fingerprint.owner_id) + " does not exist");
    }
    const uint64_t key = (static_cast<uint64_t>(fingerprint.owner) << 32) | fingerprint.owner_id;
    if (!w.fingerprint_owners.insert(key).second) {
      return Fail(error, w.name + ": invalid map: two fingerprints for owner " +
                             std::to_string(fingerprint.owner_id));
    }
  }
  ToProto(fingerprint, w.fingerprint_block.add_fingerprints());
  ++w.num_fingerprints;
  if (static_cast<uint32_t>(w.fingerprint_block.fingerprints_size()) >=
      w.options.fingerprints_per_block) {
    return w.FlushFingerprints(error);
  }
  return true;
}

bool MapWriter::Finish(std::string* error) {
  Impl& w = *impl_;
  auto fail = [&](const std::string& message) {
    Abort();
    return Fail(error, message);
  };
  if (!w.Advance(Impl::Stage::kFingerprints, "finish", error) || !w.FlushFingerprints(error)) {
    Abort();
    return false;
  }
  if (w.num_nodes != w.header.num_nodes || w.num_points != w.header.num_points ||
      w.num_edges != w.header.num_edges || w.num_fingerprints != w.header.num_fingerprints) {
    return fail(
        w.name + ": entity counts differ from the header (nodes " + std::to_string(w.num_nodes) +
        "/" + std::to_string(w.header.num_nodes) + ", points " + std::to_string(w.num_points) +
        "/" + std::to_string(w.header.num_points) + ", edges " + std::to_string(w.num_edges) + "/" +
        std::to_string(w.header.num_edges) + ", fingerprints " +
        std::to_string(w.num_fingerprints) + "/" + std::to_string(w.header.num_fingerprints) + ")");
  }
  const uint64_t index_offset = w.offset;
  std::string reason;
  if (!w.WriteChunk(ChunkType::kIndex, w.index, &reason) ||
      !w.WriteRawChunk(static_cast<uint32_t>(ChunkType::kFooter), EncodeFooterPayload(index_offset),
                       &reason)) {
    return fail(reason);
  }
  w.out->flush();
  if (!*w.out) return fail(w.name + ": flush failed: " + std::strerror(errno));
  if (!w.temporary.empty()) {
    w.file.close();
    if (w.file.fail()) return fail(w.name + ": close failed: " + std::strerror(errno));
    if (w.options.sync && !SyncPath(w.temporary, false, &reason)) return fail(reason);
    std::error_code ec;
    fs::rename(w.temporary, w.target, ec);
    if (ec) return fail(w.name + ": rename from temporary failed: " + ec.message());
    w.temporary.clear();
    if (w.options.sync) {
      const fs::path directory = w.target.has_parent_path() ? w.target.parent_path() : ".";
      // The file is in place; a failed directory sync is reported but leaves it there.
      if (!SyncPath(directory, true, &reason)) {
        w.stage = Impl::Stage::kFinished;
        return Fail(error, reason);
      }
    }
  }
  w.stage = Impl::Stage::kFinished;
  return true;
}

void MapWriter::Abort() {
  if (!impl_) return;
  if (impl_->stage != Impl::Stage::kFinished) impl_->RemoveTemporary();
  impl_->stage = Impl::Stage::kClosed;
}

uint64_t MapWriter::bytes_written() const { return impl_->offset; }

namespace {

bool WriteMapWith(const Map& map, MapWriter* writer, std::string* error) {
  std::vector<size_t> order(map.points.size());
  std::iota(order.begin(), order.end(), size_t{0});
  if (!std::is_sorted(map.points.begin(), map.points.end(),
                      [](const Point& a, const Point& b) { return a.point_id < b.point_id; })) {
    std::sort(order.begin(), order.end(),
              [&](size_t a, size_t b) { return map.points[a].point_id < map.points[b].point_id; });
  }
  for (size_t i : order) {
    if (!writer->AddPoint(map.points[i], error)) return false;
  }
  for (const Node& node : map.nodes) {
    if (!writer->AddNode(node, error)) return false;
  }
  for (const Edge& edge : map.edges) {
    if (!writer->AddEdge(edge, error)) return false;
  }
  for (const Fingerprint& f : map.fingerprints) {
    if (!writer->AddFingerprint(f, error)) return false;
  }
  return writer->Finish(error);
}

}  // namespace

bool WriteMap(const Map& map, const fs::path& path, std::string* error,
              const MapWriteOptions& options) {
  std::string reason;
  if (options.validate && !map.Validate(&reason)) {
    return Fail(error, path.string() + ": invalid map: " + reason);
  }
  // Validated as a whole already: the writer need not check each entity again.
  MapWriteOptions writer_options = options;
  writer_options.validate = false;
  MapWriter writer;
  return writer.Open(path, HeaderDataOf(map), writer_options, error) &&
         WriteMapWith(map, &writer, error);
}

bool WriteMap(const Map& map, std::ostream& stream, std::string* error,
              const MapWriteOptions& options) {
  std::string reason;
  if (options.validate && !map.Validate(&reason)) {
    return Fail(error, "<stream>: invalid map: " + reason);
  }
  MapWriteOptions writer_options = options;
  writer_options.validate = false;
  MapWriter writer;
  return writer.Open(&stream, HeaderDataOf(map), writer_options, error) &&
         WriteMapWith(map, &writer, error);
}

std::optional<Map> ReadMap(const fs::path& path, std::string* error) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) {
    return Fail(error, path.string() + ": is a directory, not a map file"), std::nullopt;
  }
  std::ifstream file(path, std::ios::binary);
  if (!file.is_open()) {
    return Fail(error, path.string() + ": cannot open: " + std::strerror(errno)), std::nullopt;
  }
  return ReadMap(file, error, path.string());
}

std::optional<Map> ReadMap(std::istream& stream, std::string* error, const std::string& name) {
  // Nothing below throws on file contents; the catch keeps the "never throws" promise against
  // allocation failure too.
  try {
    ByteSource source(&stream, name);
    if (!source.Init(error)) return std::nullopt;
    return ReadMapFromSource(&source, error);
  } catch (const std::exception& e) {
    return Fail(error, name + ": " + e.what()), std::nullopt;
  }
}

// ---------------------------------------------------------------------------------------------
// Shards.

std::string SerializeNodeShard(const NodeShard& shard) {
  proto::NodeShard message;
  message.set_format_version(kMapFormatVersion);
  ToProto(shard.node, message.mutable_node());
  for (const Point& p : shard.points) AppendToBlock(p, message.mutable_points());
  std::string bytes;
  message.SerializeToString(&bytes);
  return bytes;
}

namespace {

// The node's visible points, in visible_point_ids order, from a checked block.
bool ShardFromBlock(const Node& node, const proto::PointBlock& block, NodeShard* shard,
                    std::string* error) {
  std::unordered_map<uint32_t, size_t> position;
  position.reserve(block.point_ids_size());
  for (int i = 0; i < block.point_ids_size(); ++i) position.emplace(block.point_ids(i), i);
  shard->points.clear();
  shard->points.reserve(node.visible_point_ids.size());
  for (uint32_t id : node.visible_point_ids) {
    const auto it = position.find(id);
    if (it == position.end()) {
      return Fail(error, "node " + std::to_string(node.node_id) + ": visible point " +
                             std::to_string(id) + " missing from the shard");
    }
    shard->points.push_back(PointFromBlock(block, it->second));
    if (!ValidatePointLocal(shard->points.back(), error)) return false;
  }
  if (static_cast<size_t>(block.point_ids_size()) != node.visible_point_ids.size() ||
      position.size() != node.visible_point_ids.size()) {
    return Fail(error, "node " + std::to_string(node.node_id) +
                           ": shard holds points the node does not see");
  }
  shard->node = node;
  return true;
}

}  // namespace

std::optional<NodeShard> ParseNodeShard(const std::string& bytes, std::string* error) {
  try {
    proto::NodeShard message;
    if (!ParsePayload(bytes, &message, "node shard: ", error)) return std::nullopt;
    // A node and its points are the same in every readable version.
    if (message.format_version() < kMinMapFormatVersion ||
        message.format_version() > kMapFormatVersion) {
      return Fail(error, "node shard: unsupported format version " +
                             std::to_string(message.format_version()) + " (this build reads " +
                             std::to_string(kMinMapFormatVersion) + " to " +
                             std::to_string(kMapFormatVersion) + ")"),
             std::nullopt;
    }
    std::string reason;
    const proto::PointBlock& block = message.points();
    // Shard points follow the node's order, so ids need not increase: check sizes only.
    const Node node = FromProto(message.node());
    if (!ValidateNodeLocal(node, &reason))
      return Fail(error, "node shard: " + reason), std::nullopt;
    const size_t n = block.point_ids_size();
    if (static_cast<size_t>(block.xyz_in_world_size()) != 3 * n ||
        block.descriptors().size() != kSiftDescriptorSize * n ||
        static_cast<size_t>(block.track_lengths_size()) != n ||
        (block.has_rgb_size() != 0 &&
         (static_cast<size_t>(block.has_rgb_size()) != n || block.rgb().size() != 3 * n))) {
      return Fail(error,
                  "node shard: point arrays do not match the point count (wrong "
                  "descriptor size or missing values)"),
             std::nullopt;
    }
    NodeShard shard;
    if (!ShardFromBlock(node, block, &shard, &reason)) {
      return Fail(error, "node shard: " + reason), std::nullopt;
    }
    return shard;
  } catch (const std::exception& e) {
    return Fail(error, std::string("node shard: ") + e.what()), std::nullopt;
  }
}

// ---------------------------------------------------------------------------------------------
// Lazy reader.

struct MapReader::Impl {
  std::unique_ptr<std::istream> stream;
  std::unique_ptr<ByteSource> source;
  MapHeaderData header;
  proto::Index index;
  std::unordered_map<uint32_t, int> node_entry;  // node id -> position in index.nodes

  std::string Context(size_t chunk) const {
    const proto::ChunkEntry& e = index.chunks(static_cast<int>(chunk));
    return ChunkContext(source->name(), chunk, e.type(), e.offset());
  }

  bool ReadIndexed(size_t chunk, RawChunk* raw, std::string* error) {
    const proto::ChunkEntry& e = index.chunks(static_cast<int>(chunk));
    if (!ReadChunkAt(source.get(), e.offset(), chunk, raw, error, e.type())) return false;
    if (raw->header.length != e.length()) {
      return Fail(error, Context(chunk) + "payload length " + std::to_string(raw->header.length) +
                             " disagrees with the index (" + std::to_string(e.length()) + ")");
    }
    return true;
  }

  // Reads and checks footer, index and header; false with *error otherwise.
  bool OpenSource(const std::string& name, std::string* error) {
    ByteSource* source = this->source.get();
    uint32_t file_version = 0;
    if (!source->Init(error) || !ReadFileHeader(source, &file_version, error)) return false;
    const uint64_t size = source->size();
    if (size < kMapFileHeaderSize + kFooterChunkSize) {
      return Fail(error,
                  name + ": truncated: " + std::to_string(size) + " bytes cannot hold a footer");
    }
    // Footer: the last 32 bytes. Its chunk number is unknown until the index is read.
    const uint64_t footer_offset = size - kFooterChunkSize;
    RawChunk footer;
    std::string reason;
    if (!ReadChunkAt(source, footer_offset, kLastChunk, &footer, &reason,
                     static_cast<uint32_t>(ChunkType::kFooter))) {
      return Fail(error, reason + " (truncated or not a complete map file)");
    }
    const std::string footer_context =
        ChunkContext(name, kLastChunk, static_cast<uint32_t>(ChunkType::kFooter), footer_offset);
    uint64_t index_offset = 0;
    if (!ParseFooter(footer.payload, &index_offset, footer_context, &reason))
      return Fail(error, reason);
    if (index_offset < kMapFileHeaderSize || index_offset >= footer_offset) {
      return Fail(error, footer_context + "index offset " + std::to_string(index_offset) +
                             " outside the file");
    }
    RawChunk raw_index;
    if (!ReadChunkAt(source, index_offset, kNextToLastChunk, &raw_index, error,
                     static_cast<uint32_t>(ChunkType::kIndex))) {
      return false;
    }
    const std::string index_context = ChunkContext(
        name, kNextToLastChunk, static_cast<uint32_t>(ChunkType::kIndex), index_offset);
    if (index_offset + kChunkHeaderSize + raw_index.header.length != footer_offset) {
      return Fail(error, index_context + "does not end where the footer starts");
    }
    if (!ParsePayload(raw_index.payload, &index, index_context, error) ||
        !ValidateIndex(index, index_offset, index_context, error)) {
      return false;
    }
    if (index.chunks_size() == 0) return Fail(error, index_context + "no Header chunk");
    RawChunk raw_header;
    if (!ReadIndexed(0, &raw_header, error)) {
      return false;
    }
    proto::Header header_message;
    const std::string header_context = Context(0);
    if (!ParsePayload(raw_header.payload, &header_message, header_context, error)) {
      return false;
    }
    if (!FromProto(header_message, &header, &reason) || !ValidateHeader(header, &reason)) {
      return Fail(error, header_context + reason);
    }
    if (!CheckHeaderVersion(header, file_version, header_context, error)) return false;
    if (!CheckCounts(header, index, index_context, error)) {
      return false;
    }
    for (int i = 0; i < index.nodes_size(); ++i) node_entry.emplace(index.nodes(i).node_id(), i);
    return true;
  }

  bool LoadBlock(size_t block, proto::PointBlock* message, std::string* error) {
    const proto::PointBlockIndexEntry& entry = index.point_blocks(static_cast<int>(block));
    RawChunk raw;
    if (!ReadIndexed(entry.chunk(), &raw, error)) return false;
    const std::string context = Context(entry.chunk());
    if (!ParsePayload(raw.payload, message, context, error)) return false;
    std::string reason;
    if (!CheckPointBlock(*message, &reason)) return Fail(error, context + reason);
    if (static_cast<uint32_t>(message->point_ids_size()) != entry.num_points() ||
        message->point_ids(0) != entry.first_point_id() ||
        message->point_ids(message->point_ids_size() - 1) != entry.last_point_id()) {
      return Fail(error, context + "points disagree with the index");
    }
    return true;
  }
};

MapReader::MapReader() : impl_(std::make_unique<Impl>()) {}
MapReader::~MapReader() = default;
MapReader::MapReader(MapReader&&) noexcept = default;
MapReader& MapReader::operator=(MapReader&&) noexcept = default;

bool MapReader::Open(const fs::path& path, std::string* error) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) {
    return Fail(error, path.string() + ": is a directory, not a map file");
  }
  auto file = std::make_unique<std::ifstream>(path, std::ios::binary);
  if (!file->is_open()) {
    return Fail(error, path.string() + ": cannot open: " + std::strerror(errno));
  }
  return Open(std::move(file), path.string(), error);
}

bool MapReader::Open(std::unique_ptr<std::istream> stream, const std::string& name,
                     std::string* error) {
  impl_ = std::make_unique<Impl>();
  bool ok = false;
  try {
    impl_->stream = std::move(stream);
    impl_->source = std::make_unique<ByteSource>(impl_->stream.get(), name);
    ok = impl_->OpenSource(name, error);
  } catch (const std::exception& e) {
    Fail(error, name + ": " + e.what());
  }
  if (!ok) impl_ = std::make_unique<Impl>();
  return ok;
}

bool MapReader::is_open() const { return impl_->source != nullptr; }

const MapHeaderData& MapReader::header() const { return impl_->header; }

std::vector<uint32_t> MapReader::NodeIds() const {
  std::vector<uint32_t> ids;
  ids.reserve(impl_->index.nodes_size());
  for (const proto::NodeIndexEntry& n : impl_->index.nodes()) ids.push_back(n.node_id());
  return ids;
}

MapSummary MapReader::Summary() const {
  const MapHeaderData& h = impl_->header;
  MapSummary s;
  s.format_version = h.metadata.format_version;
  s.kind = h.metadata.kind;
  s.units = h.metadata.units;
  s.scale_source = h.metadata.scale_source;
  s.scale_factor = h.metadata.scale_factor;
  s.scale_sigma = h.metadata.scale_sigma;
  s.num_cameras = h.cameras.size();
  s.num_nodes = h.num_nodes;
  s.num_points = h.num_points;
  s.num_edges = h.num_edges;
  s.num_fingerprints = h.num_fingerprints;
  s.num_traces = h.traces.size();
  s.num_models = h.models.size();
  s.num_bytes = impl_->source ? impl_->source->size() : 0;
  uint64_t visible = 0;
  for (const proto::NodeIndexEntry& n : impl_->index.nodes()) visible += n.num_visible_points();
  s.mean_visible_points_per_node =
      h.num_nodes == 0 ? 0.0 : static_cast<double>(visible) / static_cast<double>(h.num_nodes);
  return s;
}

std::optional<Node> MapReader::LoadNode(uint32_t node_id, std::string* error) {
  if (!is_open()) return Fail(error, "MapReader: not open"), std::nullopt;
  try {
    Impl& r = *impl_;
    const auto it = r.node_entry.find(node_id);
    if (it == r.node_entry.end()) {
      return Fail(error,
                  r.source->name() + ": node " + std::to_string(node_id) + " is not in the map"),
             std::nullopt;
    }
    const proto::NodeIndexEntry& entry = r.index.nodes(it->second);
    RawChunk raw;
    if (!r.ReadIndexed(entry.chunk(), &raw, error)) return std::nullopt;
    const std::string context = r.Context(entry.chunk());
    proto::Node message;
    if (!ParsePayload(raw.payload, &message, context, error)) return std::nullopt;
    Node node = FromProto(message);
    std::string reason;
    if (!ValidateNodeLocal(node, &reason)) return Fail(error, context + reason), std::nullopt;
    Map shell;
    shell.cameras = r.header.cameras;
    shell.traces = r.header.traces;
    shell.models = r.header.models;
    const MapLookup lookup(shell);
    if (lookup.traces.count(node.trace_id) == 0 || lookup.cameras.count(node.camera_id) == 0 ||
        lookup.models.count(node.model_id) == 0) {
      return Fail(error, context + "node " + std::to_string(node.node_id) +
                             " references a trace, camera or model not in the header"),
             std::nullopt;
    }
    if (node.node_id != node_id || node.visible_point_ids.size() != entry.num_visible_points()) {
      return Fail(error, context + "node disagrees with the index"), std::nullopt;
    }
    return node;
  } catch (const std::exception& e) {
    return Fail(error, impl_->source->name() + ": " + e.what()), std::nullopt;
  }
}

std::optional<std::vector<Point>> MapReader::LoadPoints(const std::vector<uint32_t>& point_ids,
                                                        std::string* error) {
  if (!is_open()) return Fail(error, "MapReader: not open"), std::nullopt;
  try {
    Impl& r = *impl_;
    // Group the requests by block so each block is read and parsed once.
    const auto& blocks = r.index.point_blocks();
    std::vector<std::pair<int, size_t>> requests;  // (block, position in point_ids)
    requests.reserve(point_ids.size());
    for (size_t i = 0; i < point_ids.size(); ++i) {
      const uint32_t id = point_ids[i];
      const auto it = std::upper_bound(blocks.begin(), blocks.end(), id,
                                       [](uint32_t value, const proto::PointBlockIndexEntry& b) {
                                         return value < b.first_point_id();
                                       });
      if (it == blocks.begin() || id > std::prev(it)->last_point_id()) {
        return Fail(error,
                    r.source->name() + ": point " + std::to_string(id) + " is not in the map"),
               std::nullopt;
      }
      requests.emplace_back(static_cast<int>(std::distance(blocks.begin(), it) - 1), i);
    }
    std::sort(requests.begin(), requests.end());
    std::vector<Point> points(point_ids.size());
    proto::PointBlock block;
    int loaded = -1;
    for (const auto& [block_index, position] : requests) {
      if (block_index != loaded) {
        block.Clear();
        if (!r.LoadBlock(block_index, &block, error)) return std::nullopt;
        loaded = block_index;
      }
      const auto& ids = block.point_ids();
      const auto it = std::lower_bound(ids.begin(), ids.end(), point_ids[position]);
      if (it == ids.end() || *it != point_ids[position]) {
        return Fail(error, r.source->name() + ": point " + std::to_string(point_ids[position]) +
                               " is not in the map"),
               std::nullopt;
      }
      points[position] = PointFromBlock(block, static_cast<size_t>(it - ids.begin()));
      std::string reason;
      if (!ValidatePointLocal(points[position], &reason)) {
        return Fail(error, r.Context(r.index.point_blocks(block_index).chunk()) + reason),
               std::nullopt;
      }
    }
    return points;
  } catch (const std::exception& e) {
    return Fail(error, impl_->source->name() + ": " + e.what()), std::nullopt;
  }
}

std::optional<NodeShard> MapReader::LoadNodeShard(uint32_t node_id, std::string* error) {
  std::optional<Node> node = LoadNode(node_id, error);
  if (!node) return std::nullopt;
  std::optional<std::vector<Point>> points = LoadPoints(node->visible_point_ids, error);
  if (!points) return std::nullopt;
  NodeShard shard;
  shard.node = std::move(*node);
  shard.points = std::move(*points);
  return shard;
}

std::optional<std::vector<Edge>> MapReader::LoadEdges(std::string* error) {
  if (!is_open()) return Fail(error, "MapReader: not open"), std::nullopt;
  try {
    Impl& r = *impl_;
    std::vector<Edge> edges;
    for (int i = 0; i < r.index.chunks_size(); ++i) {
      if (r.index.chunks(i).type() != static_cast<uint32_t>(ChunkType::kEdgeBlock)) continue;
      RawChunk raw;
      if (!r.ReadIndexed(i, &raw, error)) return std::nullopt;
      const std::string context = r.Context(i);
      proto::EdgeBlock message;
      if (!ParsePayload(raw.payload, &message, context, error)) return std::nullopt;
      for (const proto::Edge& pe : message.edges()) {
        Edge edge;
        std::string reason;
        if (!FromProto(pe, &edge, &reason) || !ValidateEdgeLocal(edge, &reason) ||
            r.node_entry.count(edge.from_node_id) == 0 ||
            r.node_entry.count(edge.to_node_id) == 0) {
          return Fail(error, context + (reason.empty() ? "edge " + std::to_string(edge.edge_id) +
                                                             " references a missing node"
                                                       : reason)),
                 std::nullopt;
        }
        edges.push_back(std::move(edge));
      }
    }
    if (edges.size() != r.header.num_edges) {
      return Fail(error, r.source->name() + ": " + std::to_string(edges.size()) +
                             " edges, the header counts " + std::to_string(r.header.num_edges)),
             std::nullopt;
    }
    return edges;
  } catch (const std::exception& e) {
    return Fail(error, impl_->source->name() + ": " + e.what()), std::nullopt;
  }
}

std::optional<std::vector<Fingerprint>> MapReader::LoadFingerprints(std::string* error) {
  if (!is_open()) return Fail(error, "MapReader: not open"), std::nullopt;
  try {
    Impl& r = *impl_;
    std::vector<Fingerprint> fingerprints;
    for (int i = 0; i < r.index.chunks_size(); ++i) {
      if (r.index.chunks(i).type() != static_cast<uint32_t>(ChunkType::kFingerprintBlock)) continue;
      RawChunk raw;
      if (!r.ReadIndexed(i, &raw, error)) return std::nullopt;
      const std::string context = r.Context(i);
      proto::FingerprintBlock message;
      if (!ParsePayload(raw.payload, &message, context, error)) return std::nullopt;
      for (const proto::Fingerprint& pf : message.fingerprints()) {
        Fingerprint f;
        std::string reason;
        if (!FromProto(pf, &f, &reason) || !ValidateFingerprintLocal(f, &reason)) {
          return Fail(error, context + reason), std::nullopt;
        }
        fingerprints.push_back(std::move(f));
      }
    }
    if (fingerprints.size() != r.header.num_fingerprints) {
      return Fail(error, r.source->name() + ": " + std::to_string(fingerprints.size()) +
                             " fingerprints, the header counts " +
                             std::to_string(r.header.num_fingerprints)),
             std::nullopt;
    }
    return fingerprints;
  } catch (const std::exception& e) {
    return Fail(error, impl_->source->name() + ": " + e.what()), std::nullopt;
  }
}

}  // namespace emloc::core
