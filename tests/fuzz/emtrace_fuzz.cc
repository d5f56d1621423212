// Fuzz target: the project's recorded-trace reader (`.emtrace`, components/sensing/trace_format.h).
//
// Input: the bytes of a trace file, plain or gzip-compressed. They are parsed with
// ParseTraceText and read from a scratch file with ReadTraceFile (which also decompresses). A
// trace that parses is written again with WriteTraceText and parsed
// back: the writer may refuse it (std::invalid_argument for what the format cannot hold), but
// what it writes must read back as the same records without a malformed line.

#include <cstdint>
#include <cstdlib>
#include <sstream>
#include <stdexcept>
#include <string>

#include "emloc/sensing/trace_format.h"
#include "tests/fuzz/fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const emloc::fuzz::ScratchFile file(".emtrace");
  std::string error;
  if (file.Write(data, size)) {
    emloc::core::SensorTrace trace;
    (void)emloc::sensing::ReadTraceFile(file.path(), &trace, &error);
  }
  std::istringstream in(std::string(reinterpret_cast<const char*>(data), size));
  emloc::core::SensorTrace trace;
  if (!emloc::sensing::ParseTraceText(in, "fuzz.emtrace", &trace, &error)) return 0;
  std::ostringstream out;
  try {
    emloc::sensing::WriteTraceText(trace, out);
  } catch (const std::invalid_argument&) {
    return 0;
  }
  std::istringstream again(out.str());
  emloc::core::SensorTrace reread;
  if (!emloc::sensing::ParseTraceText(again, "fuzz.emtrace", &reread, &error) ||
      reread.stats.records != trace.stats.records || reread.stats.malformed != 0) {
    std::abort();
  }
  return 0;
}
