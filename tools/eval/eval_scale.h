#pragma once

// emloc_eval scale: time per frame and resident memory against map size, on the synthetic building
// (SIMULATED; synthetic_building.h), for EM-LOC at k = 1 and for the exhaustive baseline.
//
// Per size, the map file is generated once into the work directory (streamed, never held whole)
// and reused when a valid file of the same size is there. Each (method, size) runs in its own child
// process (this executable re-run with the hidden `--child METHOD --map FILE` options), so
// resident memories do not mix; the child prints one JSON line, its record, and reports its peak
// resident set (VmHWM of /proc/self/status) and its current one (VmRSS).
//  - EM-LOC: the shipped loop, as `emloc_eval policy` runs it: replay::Replay feeds the query
//    walk's raw streams (a PDR step, a WiFi scan and magnetometer samples per frame, the frame's
//    projected keypoints as its image's features: eval::BuildingWalkStreams) through a
//    localizer::DeviceLocalizer (k = 1, the component's defaults otherwise) on the DeviceMap of the
//    map file (localizer::LoadCameraMap: nodes, edges, fingerprints; the point blocks are never
//    read), and its requests are answered by a server::MatchService over the file's node shards
//    (ShardNodeSource: MapReader opens header + index, a node's shard is read when a request
//    first names it, into an LRU of 256 per-node FLANN indices). The visual map is NOT loaded.
//    The files use point blocks of 1024 points (WriteBuildingMap): the reader parses a whole block
//    per shard, and 65536-point blocks made every cold shard load parse ~10 MB.
//    Time per frame = the device's calls for the events in the frame's interval of the replay
//    clock (ReplayLog::device_times: steps, scans, magnetometer samples, the pose, PlanMatch,
//    AddMatchResult) + MatchService::Process of the requests sent in it (shard loads, index
//    builds, matching and PnP RANSAC), wall and CPU, averaged over every frame, cold cache misses
//    included. Attempts are the requests the policy made (N_eff above its threshold, one
//    outstanding request at a time), successes the answers with a pose.
//  - exhaustive: the whole map read into memory (ReadMap) and matched against every node through
//    the pose matcher's server::MatchService (in memory, every node id in the request), or, above
//    --global-above nodes (default 20000), against one global kd-tree over all points
//    (matcher::LocalizeGlobal, which the service does not offer). The first frame builds
//    the indices; it is reported as setup, and the time per frame is over the remaining frames.
//    `exhaustive` holds the mode the size uses; `exhaustive_global` the global kd-tree at every size.
// No images: the query keypoints are projected map points, so there is no extraction time.

#include <cstdint>
#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

namespace CLI {
class App;
}

namespace emloc::eval {

struct ScaleEvalOptions {
  std::vector<int> nodes;                // map sizes (node counts), one run of each method per size
  std::filesystem::path json;            // where the results are written (JSON)
  std::filesystem::path work;            // map file cache (empty: <tmp>/emloc_scale)
  int frames = 30;                       // query frames of the EM-LOC runs
  int exhaustive_frames = 6;             // query frames of the exhaustive runs (the first builds indices)
  int points_per_node = 32;              // points per map node
  uint64_t seed = 1;                     // building and walk seed
  int64_t global_above = 20000;          // exhaustive uses the global kd-tree above this many nodes
  int recovery_check_every = 1;          // EM-LOC's collapse check on every N-th WiFi scan
  std::vector<std::string> methods = {"emloc", "exhaustive", "exhaustive-global"};  // which runs
  // Hidden (the parent's child processes): one measurement of this method in this process, on
  // `map` with the single size of `nodes`, printed as one JSON line.
  std::string child;
  std::filesystem::path map;  // the child's map file

  bool Check(std::string* error) const;
};

void BindScaleEvalOptions(CLI::App& app, ScaleEvalOptions& options);

// Writes the JSON report (inputs, exhaustive_mode, and per method and size the child's record:
// ms_per_frame, rss_mb, ...; EM-LOC's also shard_loads, shard_cache_hits, fixes_applied and
// loop_ms_per_frame, the whole Replay call per frame) to options.json and one line on `out`; progress on `err`. With
// options.child set, runs that one measurement and prints its record on `out` instead. Throws
// std::runtime_error when a map cannot be written or read or a child fails.
int RunScaleEval(const ScaleEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
