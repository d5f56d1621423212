#pragma once

// A file read as a std::istream whether it is plain or gzip-compressed (told from its bytes, not
// its name: zlib's gzread passes plain files through). Streams in 64 KiB blocks, so a long trace
// is never held whole in memory. Used by the trace readers (ILC path files, .emtrace).

#include <filesystem>
#include <istream>
#include <memory>
#include <string>

namespace emloc::sensing {

class CompressedInput {
 public:
  explicit CompressedInput(const std::filesystem::path& path);
  ~CompressedInput();
  CompressedInput(const CompressedInput&) = delete;
  CompressedInput& operator=(const CompressedInput&) = delete;

  // False when the file could not be opened (open_error() says why).
  bool is_open() const;
  const std::string& open_error() const { return open_error_; }
  std::istream& stream() { return stream_; }
  // After reading to the end: empty, or why the stream ended early ("corrupt compressed data
  // (...)", "truncated compressed data").
  std::string read_error() const;

 private:
  class Buffer;
  std::unique_ptr<Buffer> buffer_;
  std::string open_error_;
  std::istream stream_;
};

}  // namespace emloc::sensing
