// Fuzz target: the Indoor Location Competition path-file reader (components/sensing/ilc_reader.h).
//
// Input: the bytes of a path file, plain text or gzip. They are written to a scratch file and read
// with ReadIlcPathFile (gzip detected from the bytes, as for a real walk), and parsed as text
// with ParseIlcPathText.

#include <cstdint>
#include <sstream>
#include <string>

#include "emloc/sensing/ilc_reader.h"
#include "tests/fuzz/fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const emloc::fuzz::ScratchFile file(".txt.gz");
  std::string error;
  if (file.Write(data, size)) {
    emloc::core::SensorTrace trace;
    (void)emloc::sensing::ReadIlcPathFile(file.path(), &trace, &error);
  }
  std::istringstream in(std::string(reinterpret_cast<const char*>(data), size));
  emloc::core::SensorTrace trace;
  emloc::sensing::ParseIlcPathText(in, "fuzz.txt", &trace);
  return 0;
}
