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
    // Cyclone 0.10.2 also lets the members of an appendable struct run past the struct's
    // DHEADER: normalize then goes on from the DHEADER's end and checks bytes the reader never
    // sees, while the reader goes on from the members' end with unchecked lengths (README.md,
    // Known limits). Only payloads whose every DHEADER holds its members are read.
    if (xcdr_version == CDR_ENC_VERSION_2 && !DelimitedBoundsHold(buffer.data(), actual_size)) {
      return false;
    }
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

  // Walks a normalized XCDR2 payload the way dds_stream_read_sample does and checks what
  // Cyclone 0.10.2's normalize does not: the members of every appendable struct end inside its
  // DHEADER, and the elements of a sequence of structs end exactly at the sequence's DHEADER.
  // Every length it follows is bounds-checked here as well, since it runs before any read. It
  // knows the op forms idlc emits for idl/msg (checked by the seeds, which are all accepted);
  // any other form is refused, as is a walk that ends elsewhere than normalize's actual_size.
  bool DelimitedBoundsHold(const void* data, uint32_t size) const {
    Walk walk{static_cast<const uint8_t*>(data), size, 0};
    return walk.Ops(descriptor_->m_ops) != nullptr && walk.off == size;
  }

  struct Walk {
    const uint8_t* data;
    uint32_t size;
    uint32_t off;

    bool Skip(uint32_t align, uint64_t bytes) {
      off = (off + align - 1) & ~(align - 1);
      if (off > size || bytes > size - off) return false;
      off += static_cast<uint32_t>(bytes);
      return true;
    }
    bool Get4(uint32_t* value) {
      if (!Skip(4, 0) || size - off < 4) return false;
      std::memcpy(value, data + off, 4);
      off += 4;
      return true;
    }
    // Size of a primitive op type in the payload, 0 for any other type.
    static uint32_t PrimitiveSize(uint32_t type) {
      switch (type) {
        case DDS_OP_VAL_1BY: case DDS_OP_VAL_BLN: return 1;
        case DDS_OP_VAL_2BY: return 2;
        case DDS_OP_VAL_4BY: return 4;
        case DDS_OP_VAL_8BY: return 8;
        default: return 0;
      }
    }
    bool Primitives(uint32_t type, uint64_t count) {
      const uint32_t bytes = PrimitiveSize(type);
      return bytes != 0 && Skip(bytes < 4 ? bytes : 4, count * bytes);  // XCDR2 aligns to <= 4
    }
    bool String() {
      uint32_t length = 0;
      return Get4(&length) && length >= 1 && Skip(1, length);
    }
    // The ops of one struct up to its RTS; returns the RTS, or nullptr.
    const uint32_t* Ops(const uint32_t* ops) {
      for (uint32_t insn; (insn = *ops) != DDS_OP_RTS;) {
        switch (DDS_OP(insn)) {
          case DDS_OP_ADR: ops = Member(insn, ops); break;
          case DDS_OP_JSR: ops = Ops(ops + DDS_OP_JUMP(insn)) != nullptr ? ops + 1 : nullptr; break;
          case DDS_OP_DLC: ops = Delimited(ops); break;
          default: return nullptr;
        }
        if (ops == nullptr) return nullptr;
      }
      return ops;
    }
    const uint32_t* Delimited(const uint32_t* ops) {
      uint32_t length = 0;
      if (!Get4(&length) || length > size - off) return nullptr;
      const uint32_t end = off + length;
      ++ops;
      for (uint32_t insn; (insn = *ops) != DDS_OP_RTS;) {
        // Every member present: what a writer of this type sends (one that knows fewer members
        // is refused by this stricter harness, not by Cyclone).
        if (DDS_OP(insn) != DDS_OP_ADR || off >= end) return nullptr;
        if ((ops = Member(insn, ops)) == nullptr || off > end) return nullptr;
      }
      off = end;
      return ops;
    }
    // One ADR op; returns the next op, or nullptr.
    const uint32_t* Member(uint32_t insn, const uint32_t* ops) {
      if ((DDS_OP_FLAGS(insn) & DDS_OP_FLAG_OPT) != 0 || DDS_OP_TYPE_FLAGS(insn) != 0) return nullptr;
      const uint32_t type = DDS_OP_TYPE(insn);
      switch (type) {
        case DDS_OP_VAL_STR: return String() ? ops + 2 : nullptr;
        case DDS_OP_VAL_BST: return String() ? ops + 3 : nullptr;
        case DDS_OP_VAL_ARR: return Primitives(DDS_OP_SUBTYPE(insn), ops[2]) ? ops + 3 : nullptr;
        case DDS_OP_VAL_EXT: {
          const uint32_t* next = Ops(ops + DDS_OP_ADR_JSR(ops[2]));
          const uint32_t jump = DDS_OP_ADR_JMP(ops[2]);
          return next != nullptr ? ops + (jump != 0 ? jump : 3) : nullptr;
        }
        case DDS_OP_VAL_SEQ: case DDS_OP_VAL_BSQ: return Sequence(insn, ops, type == DDS_OP_VAL_BSQ ? 1 : 0);
        default: return Primitives(type, 1) ? ops + 2 : nullptr;
      }
    }
    const uint32_t* Sequence(uint32_t insn, const uint32_t* ops, uint32_t bound_op) {
      const uint32_t subtype = DDS_OP_SUBTYPE(insn);
      uint32_t count = 0;
      if (subtype != DDS_OP_VAL_STU) {
        return Get4(&count) && Primitives(subtype, count) ? ops + 2 + bound_op : nullptr;
      }
      uint32_t length = 0;
      if (!Get4(&length) || length > size - off) return nullptr;
      const uint32_t end = off + length;
      // Each element takes at least its own DHEADER: a count beyond the bytes is refused early.
      if (!Get4(&count) || count > size - off) return nullptr;
      const uint32_t link = ops[3 + bound_op];
      for (uint32_t i = 0; i < count; ++i) {
        if (Ops(ops + DDS_OP_ADR_JSR(link)) == nullptr) return nullptr;  // from the ADR op
      }
      if (off != end) return nullptr;
      const uint32_t jump = DDS_OP_ADR_JMP(link);
      return ops + (jump != 0 ? jump : 4 + bound_op);
    }
  };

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
