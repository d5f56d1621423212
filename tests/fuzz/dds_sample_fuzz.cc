// Fuzz target: every DDS sample type of idl/msg as it arrives from another process.
//
// Input: byte 0 selects the type (dds_sample_types.h, modulo the count); the rest is the
// serialised payload with its 4-byte encapsulation header. The payload goes through Cyclone's
// own checks and deserialiser (dds_sample_cdr.h), the sample through runtime::Validate, and the
// sample is freed. A sample that validates is serialised again and read back, and must still
// validate (what a relay of a received sample would send).

#include <cstdint>
#include <cstdlib>
#include <string>

#include "emloc/runtime/validate.h"
#include "tests/fuzz/dds_sample_cdr.h"
#include "tests/fuzz/dds_sample_types.h"

namespace {

using emloc::fuzz::CdrType;

template <typename T>
void Run(const CdrType& type, const uint8_t* data, size_t size) {
  type.Read(data, size, [&](void* sample) {
    std::string why;
    if (!emloc::runtime::Validate(*static_cast<const T*>(sample), &why)) return;
    const std::string again = type.Serialize(sample);
    const bool read = type.Read(reinterpret_cast<const uint8_t*>(again.data()), again.size(),
                                [&](void* copy) {
                                  if (!emloc::runtime::Validate(*static_cast<const T*>(copy), &why)) {
                                    std::abort();  // valid once, valid after a round trip
                                  }
                                });
    if (!read) std::abort();  // Cyclone must read what it wrote
  });
}

using Runner = void (*)(const CdrType&, const uint8_t*, size_t);

struct Entry {
  CdrType type;
  Runner run;
};

#define EMLOC_FUZZ_DDS_ENTRY(CType, descriptor) Entry{CdrType(&descriptor), &Run<CType>},
const Entry kTypes[] = {EMLOC_FUZZ_DDS_TYPES(EMLOC_FUZZ_DDS_ENTRY)};
#undef EMLOC_FUZZ_DDS_ENTRY
constexpr size_t kNumTypes = sizeof(kTypes) / sizeof(kTypes[0]);

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const Entry& entry = kTypes[data[0] % kNumTypes];
  entry.run(entry.type, data + 1, size - 1);
  return 0;
}
