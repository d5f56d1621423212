#include "emloc/server/map_client.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <list>
#include <map>
#include <mutex>
#include <set>
#include <stdexcept>
#include <streambuf>
#include <utility>
#include <vector>

#include "emloc/core/hash.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc.h"

namespace emloc::server {
namespace {

using Clock = std::chrono::steady_clock;

struct BytesAnswer {
  std::vector<char> data;
  std::string failure;
};

}  // namespace

bool RemoteMapOptions::Check(std::string* error) const {
  auto fail = [error](const std::string& why) {
    *error = why;
    return false;
  };
  if (topic_prefix.empty()) return fail("topic_prefix must not be empty");
  if (device_id.empty() || device_id.size() > 64) return fail("device_id must have 1..64 characters");
  if (map_id.size() > 64) return fail("map_id must have at most 64 characters");
  if (info_timeout.count() <= 0 || request_timeout.count() <= 0) return fail("timeouts must be positive");
  if (max_attempts < 1) return fail("max_attempts must be >= 1");
  if (block_bytes < 4096 || block_bytes > emloc_msg_dds__kMaxMapBytes) {
    return fail("block_bytes must be in [4096, kMaxMapBytes " + std::to_string(emloc_msg_dds__kMaxMapBytes) + "]");
  }
  if (cache_blocks < 1) return fail("cache_blocks must be >= 1");
  return true;
}

struct RemoteMapFile::Shared {
  explicit Shared(RemoteMapOptions o) : options(std::move(o)) {}

  // Reads [offset, offset + length) of `version`; false with *error after max_attempts or a
  // refusal. Any thread; one request in flight per caller.
  bool Fetch(uint64_t version, uint64_t offset, uint32_t length, std::vector<char>* out, std::string* error) {
    for (int attempt = 1; attempt <= options.max_attempts; ++attempt) {
      uint64_t id = 0;
      {
        std::lock_guard<std::mutex> lock(mutex);
        if (closed) {
          *error = "cancelled";
          return false;
        }
        id = next_request_id++;
        waiting.insert(id);
        ++stats.requests;
        if (attempt > 1) ++stats.retries;
      }
      emloc_msg_dds__MapBytesRequest_ request{};
      runtime::CopyBounded(options.device_id, request.device_id);
      request.request_id = id;
      runtime::CopyBounded(map_id, request.map_id);
      request.version = version;
      request.offset = offset;
      request.length = length;
      request_writer->WriteChecked(request);
      std::unique_lock<std::mutex> lock(mutex);
      cv.wait_for(lock, options.request_timeout, [&] { return closed || answers.count(id) > 0; });
      waiting.erase(id);
      const auto it = answers.find(id);
      if (it == answers.end()) {
        if (closed) {
          *error = "cancelled";
          return false;
        }
        continue;  // lost or the server is away: ask again
      }
      BytesAnswer answer = std::move(it->second);
      answers.erase(it);
      if (!answer.failure.empty()) {
        *error = "map_server: " + answer.failure;
        return false;
      }
      if (answer.data.empty() && length > 0) {
        *error = "map_server sent no bytes at offset " + std::to_string(offset);
        return false;
      }
      *out = std::move(answer.data);
      stats.bytes_received += out->size();
      return true;
    }
    *error = "no answer from the map_server for bytes " + std::to_string(offset) + ".." +
             std::to_string(offset + length) + " of map '" + map_id + "' after " +
             std::to_string(options.max_attempts) + " request(s) of " +
             std::to_string(options.request_timeout.count()) + " ms";
    return false;
  }

  void OnBytes(const emloc_msg_dds__MapBytes_& sample) {
    if (options.device_id != sample.device_id) return;  // another device's answer
    std::lock_guard<std::mutex> lock(mutex);
    if (waiting.count(sample.request_id) == 0) {
      ++stats.stale_answers;
      return;
    }
    BytesAnswer& a = answers[sample.request_id];
    a.data.assign(reinterpret_cast<const char*>(sample.data._buffer),
                  reinterpret_cast<const char*>(sample.data._buffer) + sample.data._length);
    a.failure = sample.failure;
    cv.notify_all();
  }

  void OnInfo(const emloc_msg_dds__MapInfo_& sample) {
    if (!options.map_id.empty() && options.map_id != sample.map_id) return;
    RemoteMapInfo info;
    info.map_id = sample.map_id;
    info.version = sample.version;
    info.bytes = sample.bytes;
    info.node_count = sample.node_count;
    info.format_version = sample.format_version;
    std::lock_guard<std::mutex> lock(mutex);
    // Without a map_id the first map announced is the one followed.
    if (!latest || latest->map_id == info.map_id) latest = info;
    cv.notify_all();
  }

  void SetError(const std::string& e) {
    std::lock_guard<std::mutex> lock(mutex);
    last_error = e;
  }

  const RemoteMapOptions options;
  std::string map_id;  // fixed by WaitForInfo
  std::optional<runtime::Writer<emloc_msg_dds__MapBytesRequest_>> request_writer;
  std::optional<runtime::Reader<emloc_msg_dds__MapBytes_>> bytes_reader;
  std::optional<runtime::Reader<emloc_msg_dds__MapInfo_>> info_reader;

  mutable std::mutex mutex;
  std::condition_variable cv;
  bool closed = false;
  uint64_t next_request_id = 1;
  std::set<uint64_t> waiting;
  std::map<uint64_t, BytesAnswer> answers;
  std::optional<RemoteMapInfo> latest;
  std::string last_error;
  RemoteMapStats stats;
};

namespace {

// A read-only, seekable streambuf over a served map version: blocks fetched on demand, the
// newest `cache_blocks` kept.
class RemoteMapBuf : public std::streambuf {
 public:
  RemoteMapBuf(std::shared_ptr<RemoteMapFile::Shared> shared, RemoteMapInfo info)
      : shared_(std::move(shared)), info_(std::move(info)) {}

 protected:
  int_type underflow() override {
    if (gptr() != nullptr && gptr() < egptr()) return traits_type::to_int_type(*gptr());
    const uint64_t pos = Position();
    if (pos >= info_.bytes) return traits_type::eof();
    const uint64_t index = pos / shared_->options.block_bytes;
    std::shared_ptr<std::vector<char>> block = Block(index);
    if (!block) return traits_type::eof();
    current_ = block;
    block_start_ = index * shared_->options.block_bytes;
    char* base = current_->data();
    if (pos - block_start_ >= current_->size()) return traits_type::eof();
    setg(base, base + (pos - block_start_), base + current_->size());
    return traits_type::to_int_type(*gptr());
  }

  pos_type seekoff(off_type off, std::ios_base::seekdir dir, std::ios_base::openmode which) override {
    if ((which & std::ios_base::in) == 0) return pos_type(off_type(-1));
    int64_t base = 0;
    if (dir == std::ios_base::cur) base = static_cast<int64_t>(Position());
    if (dir == std::ios_base::end) base = static_cast<int64_t>(info_.bytes);
    return seekpos(pos_type(off_type(base + off)), which);
  }

  pos_type seekpos(pos_type pos, std::ios_base::openmode which) override {
    const off_type p = off_type(pos);
    if ((which & std::ios_base::in) == 0 || p < 0 || static_cast<uint64_t>(p) > info_.bytes) {
      return pos_type(off_type(-1));
    }
    const uint64_t target = static_cast<uint64_t>(p);
    if (eback() != nullptr && target >= block_start_ && target < block_start_ + (egptr() - eback())) {
      setg(eback(), eback() + (target - block_start_), egptr());
    } else {
      setg(nullptr, nullptr, nullptr);
      block_start_ = target;
    }
    return pos;
  }

 private:
  uint64_t Position() const {
    return eback() == nullptr ? block_start_ : block_start_ + static_cast<uint64_t>(gptr() - eback());
  }

  std::shared_ptr<std::vector<char>> Block(uint64_t index) {
    for (auto it = cache_.begin(); it != cache_.end(); ++it) {
      if (it->first == index) {
        cache_.splice(cache_.begin(), cache_, it);  // newest first
        return cache_.front().second;
      }
    }
    const uint64_t offset = index * shared_->options.block_bytes;
    const uint32_t length = static_cast<uint32_t>(
        std::min<uint64_t>(shared_->options.block_bytes, info_.bytes - offset));
    auto data = std::make_shared<std::vector<char>>();
    std::string error;
    if (!shared_->Fetch(info_.version, offset, length, data.get(), &error)) {
      shared_->SetError(error);
      return nullptr;
    }
    cache_.emplace_front(index, data);
    while (cache_.size() > shared_->options.cache_blocks) cache_.pop_back();
    return data;
  }

  std::shared_ptr<RemoteMapFile::Shared> shared_;
  const RemoteMapInfo info_;
  std::list<std::pair<uint64_t, std::shared_ptr<std::vector<char>>>> cache_;  // newest first
  std::shared_ptr<std::vector<char>> current_;  // the get area's block, kept while in use
  uint64_t block_start_ = 0;                    // file offset of the get area (or the position)
};

// An istream that owns its RemoteMapBuf.
class RemoteMapStream : public std::istream {
 public:
  explicit RemoteMapStream(std::unique_ptr<RemoteMapBuf> buf) : std::istream(buf.get()), buf_(std::move(buf)) {}

 private:
  std::unique_ptr<RemoteMapBuf> buf_;
};

}  // namespace

RemoteMapFile::RemoteMapFile(runtime::Participant& participant, RemoteMapOptions options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("RemoteMapFile: " + error);
  shared_ = std::make_shared<Shared>(std::move(options));
  Shared* s = shared_.get();
  const std::string& prefix = s->options.topic_prefix;
  // Request ids start from the clock, so that answers to an earlier run of this device are not
  // taken for answers to this one.
  s->next_request_id = static_cast<uint64_t>(Clock::now().time_since_epoch().count()) | 1u;
  s->request_writer.emplace(participant, runtime::RosTopicName(runtime::MapBytesRequestTopic(prefix)),
                            runtime::QosProfile::State(runtime::kStateDepth));
  s->bytes_reader.emplace(participant, runtime::RosTopicName(runtime::MapBytesTopic(prefix)),
                          runtime::QosProfile::State(runtime::kStateDepth),
                          [s](const emloc_msg_dds__MapBytes_& b, const dds_sample_info_t&) { s->OnBytes(b); });
  s->info_reader.emplace(participant, runtime::RosTopicName(runtime::MapInfoTopic(prefix)), runtime::QosProfile::Map(1),
                         [s](const emloc_msg_dds__MapInfo_& i, const dds_sample_info_t&) { s->OnInfo(i); });
}

void RemoteMapFile::Cancel() {
  {
    std::lock_guard<std::mutex> lock(shared_->mutex);
    shared_->closed = true;
  }
  shared_->cv.notify_all();
}

RemoteMapFile::~RemoteMapFile() {
  Cancel();
  // The readers first (their callbacks use the shared state), then the writer.
  shared_->info_reader.reset();
  shared_->bytes_reader.reset();
  shared_->request_writer.reset();
}

std::optional<RemoteMapInfo> RemoteMapFile::WaitForInfo(std::string* error) {
  Shared& s = *shared_;
  const auto end = Clock::now() + s.options.info_timeout;
  std::optional<RemoteMapInfo> info;
  {
    std::unique_lock<std::mutex> lock(s.mutex);
    s.cv.wait_until(lock, end, [&] { return s.closed || s.latest.has_value(); });
    if (s.closed) {
      *error = "cancelled";
      return std::nullopt;
    }
    info = s.latest;
  }
  const std::string which = s.options.map_id.empty() ? "any map" : "map '" + s.options.map_id + "'";
  if (!info) {
    *error = "no map_server announced " + which + " within " + std::to_string(s.options.info_timeout.count()) +
             " ms (topic " + s.options.topic_prefix + "/map_info)";
    return std::nullopt;
  }
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now());
  const auto wait = std::max(left, std::chrono::milliseconds(1000));
  if (!s.request_writer->WaitForReaders(1, wait) || !s.bytes_reader->WaitForWriters(1, wait)) {
    *error = "the map_server of map '" + info->map_id + "' announced it but serves no bytes (an older server?)";
    return std::nullopt;
  }
  s.map_id = info->map_id;
  return info;
}

std::optional<RemoteMapInfo> RemoteMapFile::Latest() const {
  std::lock_guard<std::mutex> lock(shared_->mutex);
  return shared_->latest;
}

std::unique_ptr<std::istream> RemoteMapFile::Open(const RemoteMapInfo& info) {
  if (shared_->map_id.empty()) shared_->map_id = info.map_id;
  return std::make_unique<RemoteMapStream>(std::make_unique<RemoteMapBuf>(shared_, info));
}

std::string RemoteMapFile::last_error() const {
  std::lock_guard<std::mutex> lock(shared_->mutex);
  return shared_->last_error;
}

RemoteMapStats RemoteMapFile::stats() const {
  std::lock_guard<std::mutex> lock(shared_->mutex);
  return shared_->stats;
}

MapFollower::MapFollower(runtime::Participant& participant, RemoteMapOptions options, std::string what,
                         Callbacks callbacks)
    : file_(participant, std::move(options)), what_(std::move(what)), callbacks_(std::move(callbacks)) {
  thread_ = std::thread([this] { Loop(); });
}

MapFollower::~MapFollower() { Stop(); }

void MapFollower::Stop() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();
  file_.Cancel();  // ends a wait for the server or a transfer in progress
  if (thread_.joinable()) thread_.join();
}

bool MapFollower::Wait() {
  std::unique_lock<std::mutex> lock(mutex_);
  return cv_.wait_for(lock, std::chrono::seconds(1), [this] { return stop_; });
}

bool MapFollower::Read(const RemoteMapInfo& info, std::string* error) {
  if (callbacks_.read(file_, info, error)) return true;
  const std::string why = file_.last_error();
  if (!why.empty()) *error += " (" + why + ")";
  return false;
}

void MapFollower::Loop() {
  auto stopped = [this] {
    std::lock_guard<std::mutex> lock(mutex_);
    return stop_;
  };
  uint64_t version = 0;
  for (int attempt = 1;; ++attempt) {
    if (stopped()) return;
    std::string error;
    const auto start = std::chrono::steady_clock::now();
    const std::optional<RemoteMapInfo> info = file_.WaitForInfo(&error);
    if (info) {
      const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - start);
      callbacks_.info("the map_server announced map '" + info->map_id + "' after " + std::to_string(ms.count()) + " ms");
      if (Read(*info, &error)) {
        version = info->version;
        break;
      }
    }
    if (stopped()) return;
    callbacks_.warn(what_ + ", attempt " + std::to_string(attempt) + ": " + error + "; trying again");
    if (Wait()) return;
  }
  while (!Wait()) {
    const std::optional<RemoteMapInfo> latest = file_.Latest();
    if (!latest || latest->version == version) continue;
    std::string error;
    if (Read(*latest, &error)) {
      version = latest->version;
      continue;
    }
    if (stopped()) return;
    callbacks_.warn("map '" + latest->map_id + "' version " + core::HexId(latest->version) +
                    " could not be read, staying on " + core::HexId(version) + ": " + error);
  }
}

}  // namespace emloc::server
