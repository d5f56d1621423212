// emloc_eval scale: time per frame and resident memory against map size, on the synthetic building
// (SIMULATED; synthetic_building.h), for EM-LOC at k = 1 and for the exhaustive baseline.
//
// Per size, the map file is generated once into the work directory (streamed, never held whole)
// and reused when a valid file of the same size is there. Each (method, size) runs in its own child
// process (this executable re-run with the hidden `--child` mode), so resident memories do not mix;
// the child reports its peak resident set (VmHWM of /proc/self/status) and its current one (VmRSS).
//  - EM-LOC: the side-channel graph (node positions, WiFi / magnetic fingerprints: the same values
//    the file's fingerprints hold, generated from the building) and the particle filter in memory;
//    the visual map is NOT loaded: MapReader opens the file (header + index only) and the shards of
//    proposed nodes are read on demand into an LRU cache of per-node FLANN indices (256 nodes).
//    The files use point blocks of 1024 points (WriteBuildingMap): the reader parses a whole block
//    per shard, and 65536-point blocks made every cold shard load parse ~10 MB.
//    Time per frame = filter predict + update + propose + (when proposed) shard loads, index builds,
//    matching and PnP RANSAC, averaged over every frame, cold cache misses included.
//  - exhaustive: the whole map read into memory (ReadMap) and matched against every node through
//    the per-node kd-trees of matcher::NodeMatcher, or, above --global-above nodes (default 20000),
//    against one global kd-tree over all points (NodeMatcher::MatchGlobal). The first frame builds
//    the indices; it is reported as setup, and the time per frame is over the remaining frames.
//    `exhaustive` holds the mode the size uses; `exhaustive_global` the global kd-tree at every size.
// No images: the query keypoints are projected map points, so there is no extraction time.
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <list>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <unordered_map>
#include <vector>

#include "components/core/map_io.h"
#include "tools/eval/eval_cli.h"
#include "tools/eval/eval_util.h"
#include "components/simulation/synthetic_building.h"
#include "components/localizer/localizer.h"
#include "components/matcher/localize.h"
#include "components/matcher/node_matcher.h"
#include "components/matcher/pose_estimator.h"

namespace emloc::eval {

namespace fs = std::filesystem;
namespace lc = emloc::localizer;

namespace {

constexpr const char* kUsage =
    "usage: emloc_eval scale --nodes N1,N2,... --json OUT [--work DIR] [--frames N]\n"
    "                        [--exhaustive-frames N] [--points-per-node P] [--seed S] [--global-above N]\n"
    "                        [--methods emloc,exhaustive,exhaustive-global]\n"
    "  Time per frame and resident memory vs map size on the SIMULATED synthetic building, for\n"
    "  EM-LOC (k = 1, lazy node loading through MapReader + an LRU of per-node indices) and\n"
    "  exhaustive (whole map in memory; every node, or one global kd-tree above --global-above\n"
    "  nodes). Each method and size runs in its own child process (peak RSS from /proc/self/status).\n"
    "  Map files are cached in the work directory (default: <tmp>/emloc_scale). Definitions: the\n"
    "  header of tools/eval/eval_scale.cc.\n"
    "  --frames N           query frames of the EM-LOC runs (default 30)\n"
    "  --exhaustive-frames N  query frames of the exhaustive runs (default 6; the first builds indices)\n"
    "  --points-per-node P  points per map node (default 32)\n"
    "  --seed S             building and walk seed (default 1)\n"
    "  --global-above N     exhaustive uses the global kd-tree above N nodes (default 20000)\n"
    "  --recovery-check-every N  EM-LOC's collapse check (scores every node hearing the scan's APs)\n"
    "                       on every N-th WiFi scan (default 1, the localiser's default)\n"
    "  --methods LIST       which runs (default all three; exhaustive-global = global kd-tree at every size)\n";

int UsageError(std::ostream& err, const std::string& what) { return eval::UsageError(err, "scale", what); }

// kB value of `key` in /proc/self/status, in MB.
double StatusMb(const std::string& key) {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key + ":", 0) == 0) return std::strtod(line.c_str() + key.size() + 1, nullptr) / 1024.0;
  }
  return std::nan("");
}

// Per-node matching over shards read on demand from a map file (LRU of `capacity` nodes).
class LazyNodeMatcher {
 public:
  LazyNodeMatcher(core::MapReader* reader, size_t capacity) : reader_(reader), capacity_(capacity) {}

  // Correspondences against the nodes, deduplicated by query keypoint (closest kept).
  std::vector<matcher::Correspondence> Match(const matcher::QueryFeatures& query, const std::vector<uint32_t>& nodes) {
    std::unordered_map<uint32_t, matcher::Correspondence> by_keypoint;
    for (uint32_t node : nodes) {
      Entry& e = Get(node);
      for (const auto& c : e.matcher->Match(query, {node})) {
        auto it = by_keypoint.find(c.keypoint_index);
        if (it == by_keypoint.end() || c.distance < it->second.distance) by_keypoint[c.keypoint_index] = c;
      }
    }
    std::vector<matcher::Correspondence> out;
    for (auto& [k, c] : by_keypoint) out.push_back(c);
    std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.keypoint_index < b.keypoint_index; });
    return out;
  }
  size_t loads() const { return loads_; }

 private:
  struct Entry {
    std::unique_ptr<core::Map> map;  // one node and its points (the matcher borrows it)
    std::unique_ptr<matcher::NodeMatcher> matcher;
    std::list<uint32_t>::iterator position;
  };
  Entry& Get(uint32_t node) {
    auto it = cache_.find(node);
    if (it != cache_.end()) {
      lru_.splice(lru_.begin(), lru_, it->second.position);
      return it->second;
    }
    std::string error;
    std::optional<core::NodeShard> shard = reader_->LoadNodeShard(node, &error);
    if (!shard) throw std::runtime_error(error);
    ++loads_;
    Entry e;
    e.map = std::make_unique<core::Map>();
    e.map->cameras = reader_->header().cameras;
    e.map->nodes.push_back(std::move(shard->node));
    e.map->points = std::move(shard->points);
    e.matcher = std::make_unique<matcher::NodeMatcher>(*e.map, matcher::NodeMatcherOptions{});
    if (cache_.size() >= capacity_) {
      cache_.erase(lru_.back());
      lru_.pop_back();
    }
    lru_.push_front(node);
    e.position = lru_.begin();
    return cache_.emplace(node, std::move(e)).first->second;
  }

  core::MapReader* reader_;
  size_t capacity_;
  std::list<uint32_t> lru_;
  std::unordered_map<uint32_t, Entry> cache_;
  size_t loads_ = 0;
};

struct ChildArgs {
  std::string method;
  fs::path map_path;
  long nodes = 0, points_per_node = 32, seed = 1, frames = 30;
  long recovery_check_every = 1;  // LocalizerOptions::recovery.check_every
  bool global = false;
};

// CPU time of the process (all its threads: the exhaustive matcher may use several) in ms: on a
// shared machine a frame's wall time also counts the waits for a core; its CPU time does not.
double ProcessCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

int RunChild(const ChildArgs& a, std::ostream& out, std::ostream& err) {
  using Clock = std::chrono::steady_clock;
  simulation::SyntheticBuildingOptions bo;
  bo.num_nodes = uint32_t(a.nodes);
  bo.points_per_node = uint32_t(a.points_per_node);
  bo.seed = uint64_t(a.seed);
  const simulation::SyntheticBuilding building(bo);
  simulation::QueryWalkOptions wo;
  wo.num_frames = uint32_t(a.frames);
  wo.seed = uint64_t(a.seed) + 1000;
  const std::vector<simulation::QueryFrame> frames = building.MakeWalk(wo);
  const core::Camera camera = simulation::SyntheticBuilding::Camera();
  const matcher::PoseEstimatorOptions pnp;
  std::vector<double> per_frame, cpu_per_frame;
  size_t attempts = 0, successes = 0;
  double setup_s = 0.0, filter_ms = 0.0, match_ms = 0.0;  // EM-LOC: totals of its two parts
  std::string error;
  const auto t_setup = Clock::now();
  if (a.method == "emloc") {
    const lc::LocalizerMap lmap = building.MakeLocalizerMap();
    core::MapReader reader;
    if (!reader.Open(a.map_path, &error)) throw std::runtime_error(error);
    LazyNodeMatcher lazy(&reader, 256);
    lc::LocalizerOptions options;
    options.seed = uint32_t(a.seed);
    options.recovery.check_every = int(a.recovery_check_every);
    lc::Localizer filter(lmap, options);
    setup_s = Ms(t_setup, Clock::now()) / 1000.0;
    for (size_t f = 0; f < frames.size(); ++f) {
      const auto t0 = Clock::now();
      const double c0 = ProcessCpuMs();
      if (f == 0) {
        filter.InitFromObservation(frames[f].observation, frames[f].increment.heading_map_rad);
      } else {
        filter.Predict(frames[f].increment);
        filter.Update(frames[f].observation);
      }
      const auto proposal = filter.Propose(1);
      const auto t1 = Clock::now();
      filter_ms += Ms(t0, t1);
      if (!proposal.empty()) {
        ++attempts;
        const auto corr = lazy.Match(frames[f].features, {proposal.front().node});
        const matcher::PoseEstimate pose = matcher::EstimatePose(corr, camera, pnp);
        if (pose.success) ++successes;
      }
      match_ms += Ms(t1, Clock::now());
      per_frame.push_back(Ms(t0, Clock::now()));
      cpu_per_frame.push_back(ProcessCpuMs() - c0);
    }
  } else {
    std::optional<core::Map> map = core::ReadMap(a.map_path, &error);
    if (!map) throw std::runtime_error(error);
    matcher::NodeMatcher matcher(*map, matcher::NodeMatcherOptions{});
    const std::vector<uint32_t> all = matcher::AllNodeIds(*map);
    for (size_t f = 0; f < frames.size(); ++f) {
      const auto t0 = Clock::now();
      const double c0 = ProcessCpuMs();
      const auto r = a.global ? matcher::LocalizeGlobal(matcher, frames[f].features, camera, pnp)
                              : matcher::LocalizeAgainstNodes(matcher, frames[f].features, all, camera, pnp);
      ++attempts;
      if (r.pose.success) ++successes;
      if (f == 0) {
        setup_s = Ms(t_setup, Clock::now()) / 1000.0;  // map read + index builds
      } else {
        per_frame.push_back(Ms(t0, Clock::now()));
        cpu_per_frame.push_back(ProcessCpuMs() - c0);
      }
      err << "scale: exhaustive frame " << f + 1 << "/" << frames.size() << "\n";
    }
  }
  // EM-LOC's frame 0 initialises the filter from the scan's likelihood over every node (a one-off
  // that grows with the map); the steady state is the frames after it.
  const size_t init_frames = a.method == "emloc" && per_frame.size() > 1 ? 1 : 0;
  const std::vector<double> after(per_frame.begin() + static_cast<long>(init_frames), per_frame.end());
  // Mean of v without its first `skip` entries; NaN when none are left.
  const auto mean = [](const std::vector<double>& v, size_t skip) {
    double total = 0;
    for (size_t i = skip; i < v.size(); ++i) total += v[i];
    return v.size() > skip ? total / static_cast<double>(v.size() - skip) : std::nan("");
  };
  out << "{\"ms_per_frame\": " << JsonNumber(mean(per_frame, 0))
      << ", \"median_ms\": " << JsonNumber(per_frame.empty() ? std::nan("") : Median(per_frame))
      << ", \"p95_ms\": " << JsonNumber(per_frame.empty() ? std::nan("") : Quantile(per_frame, 0.95))
      << ", \"ms_per_frame_after_init\": " << JsonNumber(mean(per_frame, init_frames))
      << ", \"median_ms_after_init\": " << JsonNumber(after.empty() ? std::nan("") : Median(after))
      << ", \"cpu_ms_per_frame\": " << JsonNumber(mean(cpu_per_frame, 0))
      << ", \"cpu_ms_per_frame_after_init\": " << JsonNumber(mean(cpu_per_frame, init_frames))
      << ", \"first_frame_ms\": " << JsonNumber(per_frame.empty() ? std::nan("") : per_frame.front())
      << ", \"rss_mb\": " << JsonNumber(StatusMb("VmHWM")) << ", \"current_rss_mb\": " << JsonNumber(StatusMb("VmRSS"))
      << ", \"sidechannel_ms_per_frame\": " << JsonNumber(a.method == "emloc" ? filter_ms / std::max<size_t>(1, per_frame.size()) : 0.0)
      << ", \"matching_ransac_ms_per_frame\": " << JsonNumber(a.method == "emloc" ? match_ms / std::max<size_t>(1, per_frame.size()) : std::nan(""))
      << ", \"setup_s\": " << JsonNumber(setup_s) << ", \"frames_timed\": " << per_frame.size()
      << ", \"attempts\": " << attempts << ", \"successes\": " << successes << "}\n";
  return 0;
}

std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

fs::path SelfPath() {
  if (const char* p = std::getenv("EMLOC_EVAL_BIN"); p && *p) return p;
  return fs::read_symlink("/proc/self/exe");
}

// Runs a child and returns its last stdout line (the JSON record); empty on failure.
std::string RunChildProcess(const std::string& command, int* status) {
  FILE* pipe = popen(command.c_str(), "r");
  if (!pipe) return "";
  std::string output;
  char buffer[4096];
  while (size_t n = fread(buffer, 1, sizeof buffer, pipe)) output.append(buffer, n);
  *status = pclose(pipe);
  while (!output.empty() && output.back() == '\n') output.pop_back();
  const size_t nl = output.rfind('\n');
  return nl == std::string::npos ? output : output.substr(nl + 1);
}

double NumberAfter(const std::string& text, const std::string& key) {
  const size_t at = text.find("\"" + key + "\":");
  if (at == std::string::npos) return std::nan("");
  return std::strtod(text.c_str() + at + key.size() + 3, nullptr);
}

}  // namespace

int RunScaleEval(const EvalArgs& args, std::ostream& out, std::ostream& err) {
  std::vector<long> sizes;
  fs::path json_path, work_dir = fs::temp_directory_path() / "emloc_scale";
  long frames = 30, exhaustive_frames = 6, points_per_node = 32, seed = 1, global_above = 20000;
  long recovery_check_every = 1;
  ChildArgs child;
  std::vector<std::string> wanted = {"emloc", "exhaustive", "exhaustive-global"};
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    std::string v;
    if (a == "-h" || a == "--help") {
      out << kUsage;
      return 0;
    } else if (a == "--nodes") {
      if (!NextValue(args, &i, &v)) return UsageError(err, "--nodes needs a comma-separated list of node counts");
      std::stringstream ss(v);
      std::string item;
      while (std::getline(ss, item, ',')) {
        long n = 0;
        if (!ParseCount(item, 20, 1000000, &n)) return UsageError(err, "--nodes: '" + item + "' is not a node count in [20, 1000000]");
        sizes.push_back(n);
      }
      if (sizes.empty()) return UsageError(err, "--nodes needs at least one node count");
    } else if (a == "--json") {
      if (!NextValue(args, &i, &v)) return UsageError(err, "--json needs a file");
      json_path = v;
    } else if (a == "--work") {
      if (!NextValue(args, &i, &v)) return UsageError(err, "--work needs a directory");
      work_dir = v;
    } else if (a == "--frames") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 2, 100000, &frames)) return UsageError(err, "--frames needs a count in [2, 100000]");
    } else if (a == "--exhaustive-frames") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 2, 100000, &exhaustive_frames)) return UsageError(err, "--exhaustive-frames needs a count in [2, 100000]");
    } else if (a == "--points-per-node") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 8, 4096, &points_per_node)) return UsageError(err, "--points-per-node needs a count in [8, 4096]");
    } else if (a == "--seed") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 0, 1L << 40, &seed)) return UsageError(err, "--seed needs a non-negative integer");
    } else if (a == "--global-above") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 0, 1L << 40, &global_above)) return UsageError(err, "--global-above needs a non-negative integer");
    } else if (a == "--recovery-check-every") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 1, 1000000, &recovery_check_every)) {
        return UsageError(err, "--recovery-check-every needs a positive integer");
      }
    } else if (a == "--methods") {
      if (!NextValue(args, &i, &v)) return UsageError(err, "--methods needs a list of emloc, exhaustive, exhaustive-global");
      wanted.clear();
      std::stringstream ss(v);
      std::string item;
      while (std::getline(ss, item, ',')) {
        if (item != "emloc" && item != "exhaustive" && item != "exhaustive-global") {
          return UsageError(err, "--methods: unknown method '" + item + "'");
        }
        wanted.push_back(item);
      }
      if (wanted.empty()) return UsageError(err, "--methods needs at least one method");
    } else if (a == "--child") {  // internal: one measurement in this process
      if (!NextValue(args, &i, &v) || (v != "emloc" && v != "exhaustive" && v != "exhaustive-global")) {
        return UsageError(err, "--child needs emloc, exhaustive or exhaustive-global");
      }
      child.method = v;
    } else if (a == "--map") {  // internal, with --child
      if (!NextValue(args, &i, &v)) return UsageError(err, "--map needs a file");
      child.map_path = v;
    } else {
      return UsageError(err, "unknown option '" + a + "'");
    }
  }
  if (!child.method.empty()) {
    if (child.map_path.empty() || sizes.size() != 1) return UsageError(err, "--child needs --map FILE and one --nodes value");
    child.nodes = sizes.front();
    child.points_per_node = points_per_node;
    child.seed = seed;
    child.frames = frames;
    child.recovery_check_every = recovery_check_every;
    child.global = child.method == "exhaustive-global";
    return RunChild(child, out, err);
  }
  if (sizes.empty()) return UsageError(err, "--nodes is required");
  if (json_path.empty()) return UsageError(err, "--json is required");
  std::error_code ec;
  fs::create_directories(work_dir, ec);
  if (ec) {
    err << "emloc_eval: error: scale: cannot create " << work_dir.string() << ": " << ec.message() << "\n";
    return 1;
  }
  const fs::path self = SelfPath();
  std::map<long, std::string> emloc, exhaustive, exhaustive_global;
  std::map<long, bool> used_global;
  for (long n : sizes) {
    const fs::path map_path = work_dir / ("building_n" + std::to_string(n) + "_p" + std::to_string(points_per_node) +
                                          "_s" + std::to_string(seed) + "_b1024.emloc");
    simulation::SyntheticBuildingOptions bo;
    bo.num_nodes = uint32_t(n);
    bo.points_per_node = uint32_t(points_per_node);
    bo.seed = uint64_t(seed);
    const simulation::SyntheticBuilding building(bo);
    std::string error;
    bool reuse = false;
    {
      core::MapReader reader;
      reuse = fs::exists(map_path) && reader.Open(map_path, &error) && reader.Summary().num_nodes == uint64_t(n) &&
              reader.Summary().num_points == building.NumPoints();
    }
    if (reuse) {
      err << "scale: " << n << " nodes: reusing " << map_path.string() << "\n";
    } else {
      err << "scale: " << n << " nodes: writing " << map_path.string() << " (" << building.NumPoints() << " points)\n";
      const auto t0 = std::chrono::steady_clock::now();
      if (!simulation::WriteBuildingMap(building, map_path, &error)) {
        err << "emloc_eval: error: scale: " << error << "\n";
        return 1;
      }
      err << "scale: " << n << " nodes: written in " << Ms(t0, std::chrono::steady_clock::now()) / 1000.0 << " s\n";
    }
    used_global[n] = n > global_above;
    std::vector<std::string> methods;
    for (const std::string m : {"emloc", "exhaustive-global", "exhaustive"}) {
      const bool want = std::find(wanted.begin(), wanted.end(), m) != wanted.end() ||
                        (m == "exhaustive-global" && used_global[n] &&
                         std::find(wanted.begin(), wanted.end(), "exhaustive") != wanted.end());
      if (want && !(m == "exhaustive" && used_global[n])) methods.push_back(m);
    }
    for (const std::string& method : methods) {
      const long method_frames = method == "emloc" ? frames : exhaustive_frames;
      const std::string command = Quote(self.string()) + " scale --child " + method + " --map " + Quote(map_path.string()) +
                                  " --nodes " + std::to_string(n) + " --points-per-node " + std::to_string(points_per_node) +
                                  " --seed " + std::to_string(seed) + " --frames " + std::to_string(method_frames) +
                                  " --recovery-check-every " + std::to_string(recovery_check_every) + " 2>/dev/null";
      err << "scale: " << n << " nodes: " << method << " ...\n";
      int status = 0;
      const std::string line = RunChildProcess(command, &status);
      if (status != 0 || line.empty() || line.front() != '{') {
        err << "emloc_eval: error: scale: child '" << method << "' for " << n << " nodes failed (status " << status << ")\n";
        return 1;
      }
      err << "scale: " << n << " nodes: " << method << " " << JsonNumber(NumberAfter(line, "ms_per_frame")) << " ms/frame ("
          << JsonNumber(NumberAfter(line, "cpu_ms_per_frame")) << " ms CPU), " << JsonNumber(NumberAfter(line, "rss_mb"))
          << " MB peak RSS\n";
      if (method == "emloc") emloc[n] = line;
      if (method == "exhaustive-global") exhaustive_global[n] = line;
      if (method == "exhaustive" || (method == "exhaustive-global" && used_global[n])) exhaustive[n] = line;
    }
  }
  std::ostringstream j;
  auto block = [&](const std::string& key, const std::map<long, std::string>& values) {
    j << "  " << JsonString(key) << ": {";
    bool first = true;
    for (const auto& [n, line] : values) {
      j << (first ? "" : ", ") << "\"" << n << "\": " << line;
      first = false;
    }
    j << "}";
  };
  j << "{\n  \"command\": \"scale\",\n  \"simulated\": true,\n  \"inputs\": {\"points_per_node\": " << points_per_node
    << ", \"frames\": " << frames << ", \"recovery_check_every\": " << recovery_check_every << ", \"exhaustive_frames\": " << exhaustive_frames << ", \"seed\": " << seed << ", \"global_above\": " << global_above << "},\n";
  j << "  \"exhaustive_mode\": {";
  bool first = true;
  for (const auto& [n, g] : used_global) {
    j << (first ? "" : ", ") << "\"" << n << "\": " << (g ? "\"global kd-tree\"" : "\"every node\"");
    first = false;
  }
  j << "},\n";
  block("emloc", emloc);
  j << ",\n";
  block("exhaustive", exhaustive);
  j << ",\n";
  block("exhaustive_global", exhaustive_global);
  j << ",\n  \"notes\": " << JsonString("SIMULATED synthetic building; rss_mb = peak resident set (VmHWM) of the child process; "
                                       "emloc per-frame time includes cold shard loads; exhaustive excludes its first frame (index builds, in setup_s); "
                                       "cpu_ms_* = the child process's CPU time over the frame (CLOCK_PROCESS_CPUTIME_ID, all threads), without the waits for a core of a shared machine")
    << "\n}\n";
  std::string error;
  if (!WriteFileAtomically(json_path, j.str(), &error)) {
    err << "emloc_eval: error: scale: " << error << "\n";
    return 1;
  }
  out << "scale: wrote " << json_path.string() << "\n";
  return 0;
}

}  // namespace emloc::eval
