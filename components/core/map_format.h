#pragma once

// Byte-level framing of the EM-LOC map file (format versions 1 to 4, the same framing). All
// integers little-endian.
//
//   offset 0   8 bytes   magic "EMLOCMAP"
//   offset 8   u32       format version (major; this build writes 4 and reads 1 to 4: version 2
//                        added Provenance.dropped_cameras to the Header, which a version-1 file
//                        lacks, version 3 Metadata.kind and fingerprint_settings, version 4
//                        Fingerprint.source and Metadata.scale_sigma; the Header's
//                        Metadata.format_version repeats this number)
//   offset 12  chunks, back to back, each:
//                u32 chunk type | u64 payload length | u32 CRC-32 (zlib crc32) of the payload
//                payload (length bytes; a protobuf message of idl/map/emloc_map.proto)
//   last chunk: Footer, payload 16 bytes = u64 byte offset of the Index chunk | "EMLOCEND"
//
// Chunk types (payload message):
//   1 Header            emloc.proto.Header: metadata, cameras, traces, models, entity counts;
//                       always the first chunk
//   2 Node              emloc.proto.Node: exactly one node, so nodes load lazily and ship alone
//   3 PointBlock        emloc.proto.PointBlock: <= 65536 points, ids strictly increasing within
//                       and across blocks, so no chunk nears protobuf's 2 GiB limit while the
//                       file may exceed it (every offset and length is u64)
//   4 EdgeBlock         emloc.proto.EdgeBlock
//   5 FingerprintBlock  emloc.proto.FingerprintBlock
//   6 Index             emloc.proto.Index: type/offset/length of every chunk before it, node id
//                       -> chunk, point id range -> block; directly before the Footer
//   7 Footer            fixed 16-byte payload above; a lazy reader seeks to end - 32
// Unknown chunk types with a valid CRC are skipped (a newer writer may add chunks; it lists them
// in the Index); a format version outside 1..4 is an error (a newer one names the newer build). The writer emits Header, PointBlocks,
// Nodes, EdgeBlocks, FingerprintBlocks, Index, Footer; a reader only relies on Header first and
// Index + Footer last.

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace emloc::core {

inline constexpr std::string_view kMapMagic = "EMLOCMAP";
inline constexpr std::string_view kMapFooterMagic = "EMLOCEND";
constexpr size_t kMapFileHeaderSize = 12;  // magic + version
constexpr size_t kChunkHeaderSize = 16;    // type + length + crc
constexpr size_t kFooterPayloadSize = 16;  // index offset + footer magic
constexpr size_t kFooterChunkSize = kChunkHeaderSize + kFooterPayloadSize;
constexpr uint32_t kMaxPointsPerBlock = 65536;

enum class ChunkType : uint32_t {
  kHeader = 1,
  kNode = 2,
  kPointBlock = 3,
  kEdgeBlock = 4,
  kFingerprintBlock = 5,
  kIndex = 6,
  kFooter = 7,
};

// "Header", "Node", ...; "Unknown(42)" for other values.
std::string ChunkTypeName(uint32_t type);

struct ChunkHeader {
  uint32_t type = 0;
  uint64_t length = 0;
  uint32_t crc = 0;
};

// zlib crc32 of the bytes (any size).
uint32_t Crc32(const void* data, size_t size);

void AppendU32(uint32_t value, std::string* out);
void AppendU64(uint64_t value, std::string* out);
uint32_t DecodeU32(const char* bytes);
uint64_t DecodeU64(const char* bytes);

// The 12 bytes that open a map file of the given version.
std::string EncodeFileHeader(uint32_t format_version);
// 16-byte chunk header for the payload (computes the CRC).
std::string EncodeChunkHeader(uint32_t type, std::string_view payload);
// Reads 16 bytes.
ChunkHeader DecodeChunkHeader(const char* bytes);
// Footer payload.
std::string EncodeFooterPayload(uint64_t index_offset);

}  // namespace emloc::core
