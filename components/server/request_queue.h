#pragma once

// The pose matcher's queue of pending match requests: bounded per device, served round-robin
// over the devices that have requests pending, so one device sending fast cannot starve the
// others. Within a device requests are served oldest first; when a device already has
// `max_per_device` pending, its oldest pending request is displaced (returned by Push, so the
// caller can answer it) — with the default bound 1 the newest request of a device wins.
//
// Threading: every method is thread-safe; Pop blocks until a request arrives or Close().

#include <condition_variable>
#include <cstddef>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace emloc::server {

template <typename Request>
class FairRequestQueue {
 public:
  // Throws std::invalid_argument when max_per_device is 0.
  explicit FairRequestQueue(size_t max_per_device) : max_per_device_(max_per_device) {
    if (max_per_device == 0) throw std::invalid_argument("max_per_device must be >= 1");
  }

  // Queues `request` for `device`; returns the requests of that device it displaced (oldest
  // first). After Close() the request itself is returned (nothing is queued any more).
  std::vector<Request> Push(const std::string& device, Request request) {
    std::vector<Request> displaced;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (closed_) {
        displaced.push_back(std::move(request));
        return displaced;
      }
      std::deque<Request>& pending = pending_[device];
      if (pending.empty()) ring_.push_back(device);
      pending.push_back(std::move(request));
      while (pending.size() > max_per_device_) {
        displaced.push_back(std::move(pending.front()));
        pending.pop_front();
      }
      ++size_;
      size_ -= displaced.size();
    }
    cv_.notify_one();
    return displaced;
  }

  // The next request (round-robin over devices); nullopt once closed.
  std::optional<Request> Pop() {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait(lock, [&] { return closed_ || !ring_.empty(); });
    if (closed_) return std::nullopt;
    const std::string device = std::move(ring_.front());
    ring_.pop_front();
    auto it = pending_.find(device);
    Request request = std::move(it->second.front());
    it->second.pop_front();
    if (it->second.empty()) {
      pending_.erase(it);
    } else {
      ring_.push_back(device);
    }
    --size_;
    return request;
  }

  // Wakes every Pop() (which then return nullopt) and returns what was still pending.
  std::vector<Request> Close() {
    std::vector<Request> left;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      closed_ = true;
      for (const std::string& device : ring_) {
        for (Request& r : pending_[device]) left.push_back(std::move(r));
      }
      ring_.clear();
      pending_.clear();
      size_ = 0;
    }
    cv_.notify_all();
    return left;
  }

  size_t size() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return size_;
  }

 private:
  const size_t max_per_device_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  bool closed_ = false;
  size_t size_ = 0;
  std::deque<std::string> ring_;                        // devices with pending requests, in turn
  std::map<std::string, std::deque<Request>> pending_;  // per device, oldest first
};

}  // namespace emloc::server
