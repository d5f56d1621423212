#pragma once

// Raw CDR bytes -> an idlc-generated C sample, the way Cyclone DDS 0.10.2 turns a received
// payload into a sample (ddsc's serdata_default_from_ser + serdata_default_to_sample): the 4-byte
// encapsulation header picks byte order, XCDR version and encoding format; the format must be
// the type's (final: plain, appendable: delimited); dds_stream_normalize checks every length,
// bound, enum and nesting against the type's ops and byte-swaps in place; only a normalized
// buffer is handed to dds_stream_read_sample. Used by the dds_sample fuzz target and by its seed
// writer (Serialize).
//
// Cyclone's public dds.h has no entry point from bytes to a sample without a domain, so this
// uses the ddsi headers Debian's cyclonedds-dev ships (ddsi_cdrstream.h, ddsi_serdata_default.h,
// ddsi_sertype.h), all DDS_EXPORTed by libddsc 0.10.2.

#include <dds/dds.h>
#include <dds/ddsi/ddsi_cdrstream.h>
#include <dds/ddsi/ddsi_serdata_default.h>
#include <dds/ddsi/ddsi_sertype.h>
#include <dds/ddsi/q_protocol.h>

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

namespace emloc::fuzz {

// The parts of a ddsi_sertype_default that normalize / read / write use, filled as
// ddsi_sertype_default_init does (which needs a domain and is not exported).
class CdrType {
 public:
  explicit CdrType(const dds_topic_descriptor_t* descriptor) : descriptor_(descriptor) {
    std::memset(&type_, 0, sizeof(type_));
    type_.type.size = descriptor->m_size;
    type_.type.align = descriptor->m_align;
    type_.type.flagset = descriptor->m_flagset;
    type_.type.keys.nkeys = 0;  // only key-only payloads (SDK_KEY) need the key table
    type_.type.ops.nops =
        dds_stream_countops(descriptor->m_ops, descriptor->m_nkeys, descriptor->m_keys);
    type_.type.ops.ops = const_cast<uint32_t*>(descriptor->m_ops);
    enum ddsi_sertype_extensibility extensibility = DDSI_SERTYPE_EXT_FINAL;
    (void)dds_stream_extensibility(descriptor->m_ops, &extensibility);
    type_.encoding_format = ddsi_sertype_extensibility_enc_format(extensibility);
    min_xcdr_version_ = dds_stream_minimum_xcdr_version(descriptor->m_ops);
    type_.write_encoding_version = static_cast<uint16_t>(min_xcdr_version_);
    type_.opt_size_xcdr1 = min_xcdr_version_ == CDR_ENC_VERSION_1
                               ? dds_stream_check_optimize(&type_.type, CDR_ENC_VERSION_1)
                               : 0;
    type_.opt_size_xcdr2 = dds_stream_check_optimize(&type_.type, CDR_ENC_VERSION_2);
  }

  const dds_topic_descriptor_t* descriptor() const { return descriptor_; }

  // Deserialises `size` bytes (encapsulation header + payload) into a zeroed sample of the type
  // and calls `use(sample)`; the sample's contents are freed afterwards. False (use not called)
  // when Cyclone would drop the payload.
  template <typename Use>
  bool Read(const uint8_t* data, size_t size, Use&& use) const {
    if (size < 4 || size - 4 > UINT32_MAX / 2) return false;
    // The identifier is two big-endian bytes on the wire; the macros compare it in memory order.
    uint16_t identifier = 0;
    std::memcpy(&identifier, data, 2);
    if (!KnownIdentifier(identifier)) return false;
    const bool bswap = !CDR_ENC_IS_NATIVE(identifier);
    const uint16_t native = CDR_ENC_TO_NATIVE(identifier);
    const uint32_t xcdr_version = ddsi_sertype_enc_id_xcdr_version(native);
    if (ddsi_sertype_enc_id_enc_format(native) != type_.encoding_format) return false;
    // The low two bits of the (big-endian) options are the padding added at the end.
    const uint32_t pad = static_cast<uint32_t>(data[3] & 3u);
    const uint32_t payload = static_cast<uint32_t>(size - 4);
    if (payload < pad) return false;
    // normalize works in place and reads aligned words: an 8-byte aligned copy, followed by
    // zeros so that the over-read of Cyclone 0.10.2's XCDR2 bug (below) stays inside it.
    std::vector<uint64_t> buffer((2 * size_t{payload} + kOverReadSlack) / 8 + 1, 0);
    std::memcpy(buffer.data(), data + 4, payload);
    uint32_t actual_size = 0;
    if (!dds_stream_normalize(buffer.data(), payload - pad, bswap, xcdr_version, &type_, false,
                              &actual_size)) {
      return false;
    }
    // Cyclone 0.10.2 checks XCDR2 arrays and sequences of 8-byte values as if their elements
    // were 4 bytes, so normalize accepts a payload up to half such an array short; reading the
    // sample then reads past the payload (README.md, Known limits). Cyclone itself delivers such
    // a sample; this harness rejects it, seen either as an actual_size past the payload or,
    // inside an appendable type (whose DHEADER bounds actual_size), as a sample that serialises
    // to more bytes than it was read from.
    if (actual_size > payload - pad) return false;
    void* sample = std::calloc(1, descriptor_->m_size);
    if (sample == nullptr) return false;
    dds_istream_t is;
    dds_istream_init(&is, actual_size, buffer.data(), xcdr_version);
    dds_stream_read_sample(&is, sample, &type_);
    dds_istream_fini(&is);
    if (WrittenSize(sample, xcdr_version) > payload - pad) {
      dds_stream_free_sample(sample, descriptor_->m_ops);
      std::free(sample);
      return false;
    }
    use(sample);
    dds_stream_free_sample(sample, descriptor_->m_ops);
    std::free(sample);
    return true;
  }

  // Encapsulation header + little-endian payload of `sample`, as a Cyclone writer of this type
  // sends it (XCDR1 for final types, XCDR2 otherwise).
  std::string Serialize(const void* sample) const {
    dds_ostream_t os;
    dds_ostream_init(&os, 0, min_xcdr_version_);
    std::string bytes;
    if (dds_stream_write_sample(&os, sample, &type_)) {
      const bool xcdr2 = min_xcdr_version_ == CDR_ENC_VERSION_2;
      uint8_t id = 0x01;  // CDR_LE
      if (xcdr2) id = type_.encoding_format == CDR_ENC_FORMAT_DELIMITED ? 0x09 : 0x07;
      bytes.push_back('\0');
      bytes.push_back(static_cast<char>(id));
      bytes.push_back('\0');
      bytes.push_back('\0');
      bytes.append(reinterpret_cast<const char*>(os.m_buffer), os.m_index);
    }
    dds_ostream_fini(&os);
    return bytes;
  }

 private:
  // Bytes past the payload the buffer keeps zeroed, besides the payload's own size.
  static constexpr size_t kOverReadSlack = 4096;

  size_t WrittenSize(const void* sample, uint32_t xcdr_version) const {
    dds_ostream_t os;
    dds_ostream_init(&os, 0, xcdr_version);
    const size_t size = dds_stream_write_sample(&os, sample, &type_) ? os.m_index : SIZE_MAX;
    dds_ostream_fini(&os);
    return size;
  }

  static bool KnownIdentifier(uint16_t id) {
    for (uint16_t known : {CDR_BE, CDR_LE, CDR2_BE, CDR2_LE, D_CDR2_BE, D_CDR2_LE, PL_CDR2_BE,
                           PL_CDR2_LE}) {
      if (id == known) return true;
    }
    return false;
  }

  const dds_topic_descriptor_t* descriptor_;
  struct ddsi_sertype_default type_;
  uint32_t min_xcdr_version_ = CDR_ENC_VERSION_1;
};

}  // namespace emloc::fuzz
