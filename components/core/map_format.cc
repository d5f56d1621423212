#include "emloc/core/map_format.h"

#include <zlib.h>

#include <algorithm>
#include <limits>

namespace emloc::core {

std::string ChunkTypeName(uint32_t type) {
  switch (static_cast<ChunkType>(type)) {
    case ChunkType::kHeader:
      return "Header";
    case ChunkType::kNode:
      return "Node";
    case ChunkType::kPointBlock:
      return "PointBlock";
    case ChunkType::kEdgeBlock:
      return "EdgeBlock";
    case ChunkType::kFingerprintBlock:
      return "FingerprintBlock";
    case ChunkType::kIndex:
      return "Index";
    case ChunkType::kFooter:
      return "Footer";
  }
  return "Unknown(" + std::to_string(type) + ")";
}

uint32_t Crc32(const void* data, size_t size) {
  // zlib takes a uInt length: feed slices so any size works.
  uLong crc = crc32(0L, Z_NULL, 0);
  const auto* bytes = static_cast<const Bytef*>(data);
  constexpr size_t kSlice = size_t{1} << 30;
  while (size > 0) {
    const size_t n = std::min(size, kSlice);
    crc = crc32(crc, bytes, static_cast<uInt>(n));
    bytes += n;
    size -= n;
  }
  return static_cast<uint32_t>(crc);
}

void AppendU32(uint32_t value, std::string* out) {
  for (int i = 0; i < 4; ++i) out->push_back(static_cast<char>((value >> (8 * i)) & 0xFF));
}

void AppendU64(uint64_t value, std::string* out) {
  for (int i = 0; i < 8; ++i) out->push_back(static_cast<char>((value >> (8 * i)) & 0xFF));
}

uint32_t DecodeU32(const char* bytes) {
  uint32_t value = 0;
  for (int i = 3; i >= 0; --i) value = (value << 8) | static_cast<uint8_t>(bytes[i]);
  return value;
}

uint64_t DecodeU64(const char* bytes) {
  uint64_t value = 0;
  for (int i = 7; i >= 0; --i) value = (value << 8) | static_cast<uint8_t>(bytes[i]);
  return value;
}

std::string EncodeFileHeader(uint32_t format_version) {
  std::string out(kMapMagic);
  AppendU32(format_version, &out);
  return out;
}

std::string EncodeChunkHeader(uint32_t type, std::string_view payload) {
  std::string out;
  out.reserve(kChunkHeaderSize);
  AppendU32(type, &out);
  AppendU64(payload.size(), &out);
  AppendU32(Crc32(payload.data(), payload.size()), &out);
  return out;
}

ChunkHeader DecodeChunkHeader(const char* bytes) {
  ChunkHeader header;
  header.type = DecodeU32(bytes);
  header.length = DecodeU64(bytes + 4);
  header.crc = DecodeU32(bytes + 12);
  return header;
}

std::string EncodeFooterPayload(uint64_t index_offset) {
  std::string out;
  AppendU64(index_offset, &out);
  out.append(kMapFooterMagic);
  return out;
}

}  // namespace emloc::core
