// Fuzz target: the EM-LOC map file (components/core/map_io.h).
//
// Input: the bytes of a map file (or of a node shard). Each input goes through
//  - ReadMap (full validation),
//  - the lazy MapReader: Open, Summary, NodeIds, LoadNodeShard of every node, LoadEdges,
//    LoadFingerprints, and every loaded shard through SerializeNodeShard -> ParseNodeShard
//    (a shard that loads must survive its own round trip),
//  - ParseNodeShard of the raw bytes (the map server's shard message),
// then again with every chunk's CRC recomputed: a mutated payload otherwise dies at the CRC check
// and the protobuf parsers and validators behind it would never see it.

#include <cstdint>
#include <cstdlib>
#include <memory>
#include <sstream>
#include <string>

#include "emloc/core/map_format.h"
#include "emloc/core/map_io.h"

namespace {

using emloc::core::kChunkHeaderSize;
using emloc::core::kMapFileHeaderSize;

// Walks the chunk chain from byte 12 and rewrites each chunk's CRC to match its payload. True
// when any CRC changed.
bool FixChunkCrcs(std::string* bytes) {
  bool changed = false;
  uint64_t offset = kMapFileHeaderSize;
  while (offset <= bytes->size() && bytes->size() - offset >= kChunkHeaderSize) {
    const emloc::core::ChunkHeader header = emloc::core::DecodeChunkHeader(bytes->data() + offset);
    const uint64_t remaining = bytes->size() - offset - kChunkHeaderSize;
    if (header.length > remaining) break;
    const uint32_t crc =
        emloc::core::Crc32(bytes->data() + offset + kChunkHeaderSize, header.length);
    if (crc != header.crc) {
      const std::string encoded = emloc::core::EncodeChunkHeader(
          header.type, std::string_view(bytes->data() + offset + kChunkHeaderSize, header.length));
      bytes->replace(offset, kChunkHeaderSize, encoded);
      changed = true;
    }
    offset += kChunkHeaderSize + header.length;
  }
  return changed;
}

void CheckShardRoundTrip(const emloc::core::NodeShard& shard) {
  std::string error;
  const std::optional<emloc::core::NodeShard> again =
      emloc::core::ParseNodeShard(emloc::core::SerializeNodeShard(shard), &error);
  if (!again || !(*again == shard)) std::abort();  // a shard the reader accepted must round-trip
}

void ReadAll(const std::string& bytes) {
  std::string error;
  {
    std::istringstream in(bytes);
    (void)emloc::core::ReadMap(in, &error, "fuzz.emloc");
  }
  {
    emloc::core::MapReader reader;
    if (reader.Open(std::make_unique<std::istringstream>(bytes), "fuzz.emloc", &error)) {
      (void)reader.Summary();
      for (uint32_t id : reader.NodeIds()) {
        const std::optional<emloc::core::NodeShard> shard = reader.LoadNodeShard(id, &error);
        if (shard) CheckShardRoundTrip(*shard);
      }
      (void)reader.LoadEdges(&error);
      (void)reader.LoadFingerprints(&error);
    }
  }
  const std::optional<emloc::core::NodeShard> shard = emloc::core::ParseNodeShard(bytes, &error);
  if (shard) CheckShardRoundTrip(*shard);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string bytes(reinterpret_cast<const char*>(data), size);
  ReadAll(bytes);
  if (FixChunkCrcs(&bytes)) ReadAll(bytes);
  return 0;
}
