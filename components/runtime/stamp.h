#pragma once

// Conversions between nanoseconds since the Unix epoch and the ROS 2
// builtin_interfaces/Time carried in every std_msgs/Header, and small helpers for filling
// idlc-generated samples.

#include <cstdint>
#include <string>
#include <vector>

#include "builtin_interfaces.h"

namespace emloc::runtime {

inline builtin_interfaces_msg_dds__Time_ ToRosTime(int64_t stamp_ns) {
  builtin_interfaces_msg_dds__Time_ t;
  int64_t sec = stamp_ns / 1000000000;
  int64_t nsec = stamp_ns % 1000000000;
  if (nsec < 0) {
    nsec += 1000000000;
    sec -= 1;
  }
  t.sec = static_cast<int32_t>(sec);
  t.nanosec = static_cast<uint32_t>(nsec);
  return t;
}

inline int64_t FromRosTime(const builtin_interfaces_msg_dds__Time_& t) {
  return static_cast<int64_t>(t.sec) * 1000000000 + static_cast<int64_t>(t.nanosec);
}

// Copies `text` into a bounded IDL string (char[N + 1]), truncating; returns
// false when it had to truncate.
template <size_t N>
bool CopyBounded(const std::string& text, char (&out)[N]) {
  const size_t n = text.size() < N - 1 ? text.size() : N - 1;
  text.copy(out, n);
  out[n] = '\0';
  return n == text.size();
}

// Points an idlc-generated sequence at `values` (no copy): the sample borrows the vector's
// buffer, which must outlive every use of the sample (a write).
template <typename Seq, typename T>
void BorrowSequence(std::vector<T>& values, Seq* seq) {
  seq->_buffer = values.data();
  seq->_length = seq->_maximum = static_cast<uint32_t>(values.size());
  seq->_release = false;
}
// The same for a sample that is only written (the writer reads the buffer, never changes it).
template <typename T, typename Seq>
void BorrowSequence(const std::vector<T>& values, Seq* seq) {
  BorrowSequence(const_cast<std::vector<T>&>(values), seq);
}

}  // namespace emloc::runtime
