#include "emloc/sensing/compressed_input.h"

#include <zlib.h>

#include <cerrno>
#include <cstring>
#include <streambuf>
#include <vector>

namespace emloc::sensing {

class CompressedInput::Buffer : public std::streambuf {
 public:
  explicit Buffer(gzFile file) : file_(file), data_(1 << 16) {}
  ~Buffer() override { gzclose(file_); }

  std::string error() const {
    if (!error_.empty()) return error_;
    if (!at_end_) return "";
    int code = Z_OK;
    gzerror(file_, &code);
    // gzread reports a stream cut off inside a member only through gzerror (Z_BUF_ERROR).
    return code == Z_OK || code == Z_STREAM_END ? "" : "truncated compressed data";
  }

 protected:
  int_type underflow() override {
    if (gptr() < egptr()) return traits_type::to_int_type(*gptr());
    if (at_end_) return traits_type::eof();
    const int n = gzread(file_, data_.data(), static_cast<unsigned>(data_.size()));
    if (n <= 0) {
      at_end_ = true;
      if (n < 0) {
        int code = 0;
        const char* message = gzerror(file_, &code);
        error_ = std::string("corrupt compressed data (") + (message ? message : "?") + ")";
      }
      return traits_type::eof();
    }
    setg(data_.data(), data_.data(), data_.data() + n);
    return traits_type::to_int_type(*gptr());
  }

 private:
  gzFile file_;
  std::vector<char> data_;
  bool at_end_ = false;
  std::string error_;
};

CompressedInput::CompressedInput(const std::filesystem::path& path) : stream_(nullptr) {
  gzFile file = gzopen(path.c_str(), "rb");
  if (file == nullptr) {
    open_error_ = std::strerror(errno);
    return;
  }
  buffer_ = std::make_unique<Buffer>(file);
  stream_.rdbuf(buffer_.get());
}

CompressedInput::~CompressedInput() { stream_.rdbuf(nullptr); }

bool CompressedInput::is_open() const { return buffer_ != nullptr; }

std::string CompressedInput::read_error() const { return buffer_ ? buffer_->error() : open_error_; }

}  // namespace emloc::sensing
