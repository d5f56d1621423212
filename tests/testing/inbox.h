#pragma once

// A thread-safe collector for samples that arrive on DDS listener threads, with
// a bounded wait for the n-th one.

#include <chrono>
#include <condition_variable>
#include <mutex>
#include <vector>

namespace emloc::testing {

template <typename Item>
class Inbox {
 public:
  void Push(Item item) {
    std::lock_guard<std::mutex> lock(mutex_);
    items_.push_back(std::move(item));
    cv_.notify_all();
  }
  // True once at least n items arrived; false on timeout.
  bool WaitFor(size_t n, std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(mutex_);
    return cv_.wait_for(lock, timeout, [&] { return items_.size() >= n; });
  }
  std::vector<Item> items() {
    std::lock_guard<std::mutex> lock(mutex_);
    return items_;
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<Item> items_;
};

}  // namespace emloc::testing
