#pragma once

// A map file read over DDS: a device without the file reads the map a map_server serves
// (MapInfo, MapBytesRequest -> MapBytes) through a seekable std::istream, so core::MapReader and
// everything above it (localizer::LoadCameraMap) read it exactly as a local file, CRC checks
// included. The stream fetches the blocks it touches on demand and keeps the newest few; only
// the chunks a reader asks for cross the network (the localizer never fetches point blocks).
//
// Robustness: a byte request unanswered within request_timeout is sent again (a lost sample, a
// map_server restarting), up to max_attempts; an answer naming another version, or a read
// failure on the server, ends the read with that reason (last_error()). A stream read that fails
// sets the stream's failbit, which MapReader reports as a short read; callers add last_error().
//
// This library links DDS (through emloc::runtime); it is the device side of map_server, used by
// the localizer and localization_monitor components (MapFollower below). Threading: RemoteMapFile and its streams may be used from any one
// thread at a time each; the DDS callbacks only hand answers over under a lock.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <istream>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "emloc/runtime/dds.h"

namespace emloc::server {

struct RemoteMapOptions {
  std::string topic_prefix = "emloc";
  std::string device_id;                              // the key of this device's byte requests
  std::string map_id;                                 // the map to read; empty: the first announced
  std::chrono::milliseconds info_timeout{30000};      // waiting for MapInfo and the server's endpoints
  std::chrono::milliseconds request_timeout{2000};    // one byte request, then it is sent again
  int max_attempts = 15;                              // per block: 30 s with the default timeout
  uint32_t block_bytes = 256 * 1024;                  // bytes per request (<= kMaxMapBytes)
  size_t cache_blocks = 16;                           // blocks kept per stream (LRU)

  bool Check(std::string* error) const;
};

// What MapInfo says about the served file.
struct RemoteMapInfo {
  std::string map_id;
  uint64_t version = 0;     // content id; byte requests name it
  uint64_t bytes = 0;       // file size
  uint64_t node_count = 0;
  uint32_t format_version = 0;
};

struct RemoteMapStats {
  uint64_t requests = 0;        // byte requests sent, retries included
  uint64_t retries = 0;         // of those, sent again after a timeout
  uint64_t bytes_received = 0;
  uint64_t stale_answers = 0;   // answers to requests no longer waited for (late duplicates)
};

class RemoteMapFile {
 public:
  // Throws runtime::DdsError when the endpoints cannot be created, std::invalid_argument for
  // options that fail Check().
  RemoteMapFile(runtime::Participant& participant, RemoteMapOptions options);
  ~RemoteMapFile();
  RemoteMapFile(const RemoteMapFile&) = delete;
  RemoteMapFile& operator=(const RemoteMapFile&) = delete;

  // Waits up to info_timeout for the MapInfo of options.map_id (transient-local: a late joiner
  // gets it at once) and for the server's byte endpoints. nullopt with *error on timeout.
  std::optional<RemoteMapInfo> WaitForInfo(std::string* error);

  // The newest MapInfo seen for the map (a new version appears here when the server announces
  // one); nullopt before the first.
  std::optional<RemoteMapInfo> Latest() const;

  // A seekable stream over the bytes of `info`'s version. Reads block while blocks are fetched.
  // Read it while this RemoteMapFile lives (it shares its DDS endpoints); a read after the
  // RemoteMapFile was destroyed fails.
  std::unique_ptr<std::istream> Open(const RemoteMapInfo& info);

  // Ends a WaitForInfo or a read in progress and every later one (they fail with "cancelled");
  // from any thread.
  void Cancel();

  // Why the last read failed ("" when none did): a timeout, a refused version, a server error.
  std::string last_error() const;
  RemoteMapStats stats() const;

  struct Shared;  // the DDS endpoints and the answers, shared with the streams

 private:
  std::shared_ptr<Shared> shared_;
};

// Follows the map a map_server serves, on its own thread: waits for its MapInfo and reads that
// version with `read` (a failure, e.g. no server yet or a broken transfer, is passed to `warn` and
// tried again every second), then reads every new version the server announces (one that does not
// read is passed to `warn` and tried again while it is the newest). What a localizer does with its
// map and a localization_monitor with its view (map_source: server).
class MapFollower {
 public:
  struct Callbacks {
    // Reads `info`'s version through file.Open(info) and takes it; false with *error (the
    // follower adds the file's last_error()).
    std::function<bool(RemoteMapFile& file, const RemoteMapInfo& info, std::string* error)> read;
    std::function<void(const std::string&)> info;  // one log line
    std::function<void(const std::string&)> warn;  // one log line
  };
  // `what` names the map in warnings ("map from the map_server"). Starts the thread. Throws as
  // RemoteMapFile does.
  MapFollower(runtime::Participant& participant, RemoteMapOptions options, std::string what, Callbacks callbacks);
  ~MapFollower();  // Stop()
  MapFollower(const MapFollower&) = delete;
  MapFollower& operator=(const MapFollower&) = delete;

  // Ends a wait or a transfer in progress and joins the thread; not from a callback.
  void Stop();

 private:
  void Loop();
  bool Read(const RemoteMapInfo& info, std::string* error);
  bool Wait();  // up to 1 s; true once stopped

  RemoteMapFile file_;
  const std::string what_;
  const Callbacks callbacks_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stop_ = false;  // under mutex_
  std::thread thread_;  // last: started once the rest exists
};

}  // namespace emloc::server
