// emloc_eval scale: see eval_scale.h.

#include "tools/eval/eval_scale.h"

#include <sys/wait.h>

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

#include "components/core/camera.h"
#include "components/core/map_io.h"
#include "components/core/statistics.h"
#include "components/core/time.h"
#include "components/localizer/device_localizer.h"
#include "components/matcher/localize.h"
#include "components/matcher/node_matcher.h"
#include "components/replay/replay.h"
#include "components/server/match_service.h"
#include "components/simulation/synthetic_building.h"
#include "tools/common/cli.h"
#include "tools/common/json.h"
#include "tools/eval/policy_scenario.h"

namespace emloc::eval {

namespace fs = std::filesystem;
namespace lc = emloc::localizer;

namespace {

using Clock = std::chrono::steady_clock;
using core::MsSince;
using tools::Json;
using tools::Real;

const std::vector<std::string> kMethodNames = {"emloc", "exhaustive", "exhaustive-global"};

// kB value of `key` in /proc/self/status, in MB.
double StatusMb(const std::string& key) {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key + ":", 0) == 0) return std::strtod(line.c_str() + key.size() + 1, nullptr) / 1024.0;
  }
  return std::nan("");
}

// What a child measured.
struct ChildTimes {
  std::vector<double> per_frame, cpu_per_frame;  // ms per timed frame: wall, CPU
  size_t attempts = 0, successes = 0;
  double setup_s = 0.0, filter_ms = 0.0, match_ms = 0.0;  // EM-LOC: totals of the device and the service
  Json extra = Json::object();                            // method-specific counters
};

// EM-LOC at k = 1, the shipped loop: replay::Replay feeds the walk's raw streams (PDR steps, WiFi
// scans, magnetometer samples, each frame's projected keypoints as its image's features; the
// same streams as `emloc_eval policy`'s synthetic scenario) through a localizer::DeviceLocalizer
// on the map file's DeviceMap (LoadCameraMap: nodes, edges and fingerprints, never the points)
// and answers its requests with a server::MatchService over the file's node shards (an LRU of
// kShardCacheNodes per-node indices). A frame's time: the device's calls for the events of its
// interval of the replay clock (ReplayLog::device_times) plus the MatchService::Process calls of
// the requests sent in it (ReplayLog::Answer::process_ms), wall and process CPU.
constexpr uint32_t kShardCacheNodes = 256;

ChildTimes MeasureEmloc(const ScaleEvalOptions& options, const std::vector<simulation::QueryFrame>& frames) {
  const auto t_setup = Clock::now();
  std::string error;
  const std::optional<lc::DeviceMap> device_map =
      lc::LoadCameraMap(options.map, 1.0, sidechannel::WifiFingerprintOptions{}, &error);
  if (!device_map) throw std::runtime_error(error);
  server::MatchServiceOptions service_options;  // the pose_matcher's defaults
  service_options.map_id = device_map->map_id;
  service_options.matcher.cache_nodes = kShardCacheNodes;
  const std::unique_ptr<server::MatchService> service =
      server::MatchService::OpenShards(options.map, service_options, &error);
  if (!service) throw std::runtime_error(error);
  lc::DeviceLocalizerOptions device_options;  // the localizer component's defaults, but k = 1
  device_options.online.filter.seed = static_cast<uint32_t>(options.seed);
  device_options.online.filter.recovery.check_every = options.recovery_check_every;
  device_options.propose_k = 1;
  lc::DeviceLocalizer device(*device_map, device_options);
  ChildTimes t;
  t.setup_s = MsSince(t_setup) / 1000.0;

  const replay::DeviceStreams streams =
      BuildingWalkStreams(frames, *device_map, simulation::SyntheticBuilding::Camera());
  replay::ReplayOptions replay_options;  // measured latency, as `emloc_eval policy`
  replay_options.record_device_times = true;
  const auto t_loop = Clock::now();
  const double c_loop = core::ProcessCpuMs();
  const replay::ReplayLog log = replay::Replay(streams, &device, service.get(), device_map->map_id, replay_options);
  const double loop_ms = MsSince(t_loop), loop_cpu_ms = core::ProcessCpuMs() - c_loop;

  std::vector<int64_t> stamps;
  for (const simulation::QueryFrame& f : frames) stamps.push_back(f.stamp_ns);
  const auto frame_at = [&](int64_t stamp_ns) {  // the frame whose interval holds stamp_ns
    const auto it = std::upper_bound(stamps.begin(), stamps.end(), stamp_ns);
    return it == stamps.begin() ? size_t{0} : static_cast<size_t>(it - stamps.begin()) - 1;
  };
  t.per_frame.assign(frames.size(), 0.0);
  t.cpu_per_frame.assign(frames.size(), 0.0);
  for (const replay::ReplayLog::DeviceTime& d : log.device_times) {
    t.per_frame[frame_at(d.stamp_ns)] += d.ms;
    t.cpu_per_frame[frame_at(d.stamp_ns)] += d.cpu_ms;
    t.filter_ms += d.ms;
  }
  std::unordered_map<uint64_t, const replay::ReplayLog::Answer*> answer_of;
  for (const replay::ReplayLog::Answer& a : log.answers) answer_of[a.request_id] = &a;
  size_t applied = 0;
  for (const replay::ReplayLog::Request& r : log.requests) {
    const auto it = answer_of.find(r.plan.request_id);
    if (it == answer_of.end()) throw std::logic_error("scale: a request without answer");
    const replay::ReplayLog::Answer& a = *it->second;
    // A refusal of the query itself means the experiment's inputs are broken.
    if (a.answer.failure.rfind("features:", 0) == 0 || a.answer.failure.rfind("camera_info", 0) == 0 ||
        a.answer.failure.rfind("map", 0) == 0) {
      throw std::runtime_error("scale: the matcher refused a request: " + a.answer.failure);
    }
    ++t.attempts;
    if (a.answer.success) ++t.successes;
    if (a.outcome == lc::DeviceLocalizer::MatchOutcome::kApplied) ++applied;
    t.per_frame[frame_at(r.sent_ns)] += a.process_ms;
    t.cpu_per_frame[frame_at(r.sent_ns)] += a.process_cpu_ms;
    t.match_ms += a.process_ms;
  }
  const server::MatchServiceStats stats = service->stats();
  t.extra["fixes_applied"] = applied;
  t.extra["refused_inputs"] = log.refused_inputs;
  t.extra["device_events"] = log.device_times.size();
  t.extra["shard_loads"] = stats.shard_loads;
  t.extra["shard_cache_hits"] = stats.cache_hits;
  t.extra["shard_cache_nodes"] = kShardCacheNodes;
  // The whole Replay call over the frames: the loop's own bookkeeping (event queue, pose log)
  // included, which the per-frame sums leave out.
  t.extra["loop_ms_per_frame"] = Real(loop_ms / static_cast<double>(std::max<size_t>(1, frames.size())));
  t.extra["loop_cpu_ms_per_frame"] = Real(loop_cpu_ms / static_cast<double>(std::max<size_t>(1, frames.size())));
  return t;
}

// Exhaustive over the whole map in memory; the first frame (index builds) counts as setup. Every
// node: the pose matcher's MatchService (in memory) with every node id in the request; the global
// kd-tree (which the service does not have): matcher::LocalizeGlobal with the service's defaults.
ChildTimes MeasureExhaustive(const ScaleEvalOptions& options, const std::vector<simulation::QueryFrame>& frames,
                             std::ostream& err) {
  const auto t_setup = Clock::now();
  const core::Camera camera = simulation::SyntheticBuilding::Camera();
  const bool global = options.child == "exhaustive-global";
  std::string error;
  std::optional<core::Map> map = core::ReadMap(options.map, &error);
  if (!map) throw std::runtime_error(error);
  server::MatchServiceOptions service_options;
  service_options.map_id = options.map.stem().string();
  std::optional<server::MatchService> service;
  std::optional<matcher::NodeMatcher> global_matcher;
  if (global) {
    global_matcher.emplace(*map, service_options.matcher);
  } else {
    service.emplace(*map, service_options);
  }
  server::MatchQuery query;
  query.node_ids = matcher::AllNodeIds(*map);
  query.camera = core::ToRosCamera(camera);
  ChildTimes t;
  for (size_t f = 0; f < frames.size(); ++f) {
    const auto t0 = Clock::now();
    const double c0 = core::ProcessCpuMs();
    bool success = false;
    if (global) {
      success = matcher::LocalizeGlobal(*global_matcher, frames[f].features, camera, service_options.pose).pose.success;
    } else {
      query.features = frames[f].features;
      const server::MatchAnswer a = service->Process(query);
      if (a.failure.rfind("features:", 0) == 0 || a.failure.rfind("camera_info", 0) == 0) {
        throw std::runtime_error("scale: the matcher refused frame " + std::to_string(f) + ": " + a.failure);
      }
      success = a.success;
    }
    ++t.attempts;
    if (success) ++t.successes;
    if (f == 0) {
      t.setup_s = MsSince(t_setup) / 1000.0;  // map read + index builds
    } else {
      t.per_frame.push_back(MsSince(t0));
      t.cpu_per_frame.push_back(core::ProcessCpuMs() - c0);
    }
    err << "scale: exhaustive frame " << f + 1 << "/" << frames.size() << "\n";
  }
  return t;
}

// The child's record: the times and memory of its one measurement.
Json ChildRecord(const ChildTimes& t, bool emloc) {
  // EM-LOC's frame 0 initialises the filter from the scan's likelihood over every node (a one-off
  // that grows with the map); the steady state is the frames after it.
  const std::vector<double>& per_frame = t.per_frame;
  const size_t init_frames = emloc && per_frame.size() > 1 ? 1 : 0;
  const std::vector<double> after(per_frame.begin() + static_cast<long>(init_frames), per_frame.end());
  // Mean of v without its first `skip` entries; NaN when none are left.
  const auto mean = [](const std::vector<double>& v, size_t skip) {
    double total = 0;
    for (size_t i = skip; i < v.size(); ++i) total += v[i];
    return v.size() > skip ? total / static_cast<double>(v.size() - skip) : std::nan("");
  };
  const double frames = static_cast<double>(std::max<size_t>(1, per_frame.size()));
  Json j;
  j["ms_per_frame"] = Real(mean(per_frame, 0));
  j["median_ms"] = Real(per_frame.empty() ? std::nan("") : core::Median(per_frame));
  j["p95_ms"] = Real(per_frame.empty() ? std::nan("") : core::Quantile(per_frame, 0.95));
  j["ms_per_frame_after_init"] = Real(mean(per_frame, init_frames));
  j["median_ms_after_init"] = Real(after.empty() ? std::nan("") : core::Median(after));
  j["cpu_ms_per_frame"] = Real(mean(t.cpu_per_frame, 0));
  j["cpu_ms_per_frame_after_init"] = Real(mean(t.cpu_per_frame, init_frames));
  j["first_frame_ms"] = Real(per_frame.empty() ? std::nan("") : per_frame.front());
  j["rss_mb"] = Real(StatusMb("VmHWM"));
  j["current_rss_mb"] = Real(StatusMb("VmRSS"));
  j["sidechannel_ms_per_frame"] = Real(emloc ? t.filter_ms / frames : 0.0);
  j["matching_ransac_ms_per_frame"] = Real(emloc ? t.match_ms / frames : std::nan(""));
  j["setup_s"] = Real(t.setup_s);
  j["frames_timed"] = per_frame.size();
  j["attempts"] = t.attempts;
  j["successes"] = t.successes;
  for (const auto& [key, value] : t.extra.items()) j[key] = value;
  return j;
}

// The hidden child mode: one measurement in this process, its record as one line on `out`.
int RunChild(const ScaleEvalOptions& options, std::ostream& out, std::ostream& err) {
  simulation::SyntheticBuildingOptions bo;
  bo.num_nodes = uint32_t(options.nodes.front());
  bo.points_per_node = uint32_t(options.points_per_node);
  bo.seed = options.seed;
  const simulation::SyntheticBuilding building(bo);
  simulation::QueryWalkOptions wo;
  wo.num_frames = uint32_t(options.frames);
  wo.seed = options.seed + 1000;
  const std::vector<simulation::QueryFrame> frames = building.MakeWalk(wo);
  const bool emloc = options.child == "emloc";
  const ChildTimes t = emloc ? MeasureEmloc(options, frames) : MeasureExhaustive(options, frames, err);
  out << ChildRecord(t, emloc).dump() << "\n";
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

// The map file of `n` nodes in the work directory: reused when a valid one is there, else written.
fs::path PrepareMap(const ScaleEvalOptions& options, const fs::path& work_dir, int n, std::ostream& err) {
  const fs::path map_path = work_dir / ("building_n" + std::to_string(n) + "_p" + std::to_string(options.points_per_node) +
                                        "_s" + std::to_string(options.seed) + "_b1024.emloc");
  simulation::SyntheticBuildingOptions bo;
  bo.num_nodes = uint32_t(n);
  bo.points_per_node = uint32_t(options.points_per_node);
  bo.seed = options.seed;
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
    return map_path;
  }
  err << "scale: " << n << " nodes: writing " << map_path.string() << " (" << building.NumPoints() << " points)\n";
  const auto t0 = Clock::now();
  if (!simulation::WriteBuildingMap(building, map_path, &error)) throw std::runtime_error(error);
  err << "scale: " << n << " nodes: written in " << MsSince(t0) / 1000.0 << " s\n";
  return map_path;
}

bool Wanted(const ScaleEvalOptions& options, const std::string& method) {
  return std::find(options.methods.begin(), options.methods.end(), method) != options.methods.end();
}

// The child runs of one size, in run order: exhaustive above --global-above is the global kd-tree.
std::vector<std::string> MethodsFor(const ScaleEvalOptions& options, bool global) {
  std::vector<std::string> methods;
  for (const std::string m : {"emloc", "exhaustive-global", "exhaustive"}) {
    const bool want = Wanted(options, m) || (m == "exhaustive-global" && global && Wanted(options, "exhaustive"));
    if (want && !(m == "exhaustive" && global)) methods.push_back(m);
  }
  return methods;
}

// Runs one child (this executable, hidden --child mode) and returns its record.
Json MeasureInChild(const ScaleEvalOptions& options, const fs::path& map_path, int n, const std::string& method,
                    std::ostream& err) {
  const int method_frames = method == "emloc" ? options.frames : options.exhaustive_frames;
  const std::string command = Quote(SelfPath().string()) + " scale --child " + method + " --map " +
                              Quote(map_path.string()) + " --nodes " + std::to_string(n) + " --points-per-node " +
                              std::to_string(options.points_per_node) + " --seed " + std::to_string(options.seed) +
                              " --frames " + std::to_string(method_frames) + " --recovery-check-every " +
                              std::to_string(options.recovery_check_every) + " 2>/dev/null";
  err << "scale: " << n << " nodes: " << method << " ...\n";
  int status = 0;
  const std::string line = RunChildProcess(command, &status);
  Json record = Json::parse(line, nullptr, false);
  if (status != 0 || !record.is_object()) {
    throw std::runtime_error("child '" + method + "' for " + std::to_string(n) + " nodes failed (status " +
                             std::to_string(status) + ")");
  }
  err << "scale: " << n << " nodes: " << method << " " << record["ms_per_frame"] << " ms/frame ("
      << record["cpu_ms_per_frame"] << " ms CPU), " << record["rss_mb"] << " MB peak RSS\n";
  return record;
}

// Per method, size -> record (sizes in increasing order, as std::map keeps them).
struct ScaleResults {
  std::map<int, bool> used_global;  // exhaustive ran the global kd-tree at this size
  std::map<int, Json> emloc, exhaustive, exhaustive_global;
};

Json ReportJson(const ScaleEvalOptions& options, const ScaleResults& results) {
  const auto by_size = [](const std::map<int, Json>& records) {
    Json j = Json::object();
    for (const auto& [n, record] : records) j[std::to_string(n)] = record;
    return j;
  };
  Json j;
  j["command"] = "scale";
  j["simulated"] = true;
  j["inputs"] = {{"points_per_node", options.points_per_node},
                 {"frames", options.frames},
                 {"recovery_check_every", options.recovery_check_every},
                 {"exhaustive_frames", options.exhaustive_frames},
                 {"seed", options.seed},
                 {"global_above", options.global_above}};
  Json mode = Json::object();
  for (const auto& [n, global] : results.used_global) mode[std::to_string(n)] = global ? "global kd-tree" : "every node";
  j["exhaustive_mode"] = mode;
  j["emloc"] = by_size(results.emloc);
  j["exhaustive"] = by_size(results.exhaustive);
  j["exhaustive_global"] = by_size(results.exhaustive_global);
  j["notes"] =
      "SIMULATED synthetic building; rss_mb = peak resident set (VmHWM) of the child process; "
      "emloc runs the shipped loop (replay::Replay over localizer::DeviceLocalizer + server::MatchService on node "
      "shards): a frame's time = the device's calls for its events + the MatchService::Process calls of the requests "
      "sent in it, cold shard loads included; attempts = the requests the policy made; exhaustive excludes its first frame (index builds, in setup_s); "
      "cpu_ms_* = the child process's CPU time over the frame (CLOCK_PROCESS_CPUTIME_ID, all threads), without the "
      "waits for a core of a shared machine";
  return j;
}

}  // namespace

bool ScaleEvalOptions::Check(std::string* error) const {
  if (!child.empty()) {
    if (std::find(kMethodNames.begin(), kMethodNames.end(), child) == kMethodNames.end()) {
      *error = "--child needs emloc, exhaustive or exhaustive-global";
      return false;
    }
    if (map.empty() || nodes.size() != 1) {
      *error = "--child needs --map FILE and one --nodes value";
      return false;
    }
    return true;
  }
  if (nodes.empty()) {
    *error = "--nodes is required";
  } else if (json.empty()) {
    *error = "--json is required";
  } else if (methods.empty()) {
    *error = "--methods needs at least one method";
  } else {
    return true;
  }
  return false;
}

void BindScaleEvalOptions(CLI::App& app, ScaleEvalOptions& o) {
  app.add_option("--nodes", o.nodes, "map sizes, comma-separated node counts")
      ->required()
      ->delimiter(',')
      ->check(CLI::Range(20, 1000000))
      ->type_name("N1,N2,...");
  app.add_option("--json", o.json, "where to write the results (JSON); required")->type_name("OUT");
  app.add_option("--work", o.work, "map file cache (default: <tmp>/emloc_scale)")->type_name("DIR");
  app.add_option("--frames", o.frames, "query frames of the EM-LOC runs (default 30)")
      ->check(CLI::Range(2, 100000))
      ->type_name("N");
  app.add_option("--exhaustive-frames", o.exhaustive_frames,
                 "query frames of the exhaustive runs (default 6; the first builds indices)")
      ->check(CLI::Range(2, 100000))
      ->type_name("N");
  app.add_option("--points-per-node", o.points_per_node, "points per map node (default 32)")
      ->check(CLI::Range(8, 4096))
      ->type_name("P");
  app.add_option("--seed", o.seed, "building and walk seed (default 1)")
      ->check(CLI::Range(uint64_t{0}, uint64_t{1} << 40))  // "-3" wraps to above the bound
      ->type_name("S");
  app.add_option("--global-above", o.global_above, "exhaustive uses the global kd-tree above N nodes (default 20000)")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40))
      ->type_name("N");
  app.add_option("--recovery-check-every", o.recovery_check_every,
                 "EM-LOC's collapse check (scores every node hearing the scan's APs) on every N-th WiFi scan "
                 "(default 1, the localiser's default)")
      ->check(CLI::Range(1, 1000000))
      ->type_name("N");
  app.add_option("--methods", o.methods,
                 "which runs (default all three; exhaustive-global = global kd-tree at every size)")
      ->delimiter(',')
      ->check(CLI::IsMember(kMethodNames))
      ->type_name("LIST");
  // The parent's child processes (internal). Hidden options have no name in CLI11's messages, so
  // Check() tests the method.
  app.add_option("--child", o.child, "internal: one measurement of METHOD in this process")->group("");
  app.add_option("--map", o.map, "internal, with --child: the map file")->group("");
  app.footer(
      "Time per frame and resident memory vs map size on the SIMULATED synthetic building, for EM-LOC (k = 1, the "
      "shipped loop: replay::Replay over a DeviceLocalizer on the map file without its points and a MatchService "
      "over its node shards, an LRU of 256 node indices) and exhaustive (whole map in memory; every "
      "node, or one global kd-tree above --global-above nodes). Each method and size runs in its own child process "
      "(peak RSS from /proc/self/status). Map files are cached in the work directory. Definitions: the header of "
      "tools/eval/eval_scale.h.");
}

int RunScaleEval(const ScaleEvalOptions& options, std::ostream& out, std::ostream& err) {
  if (!options.child.empty()) return RunChild(options, out, err);
  const fs::path work_dir = options.work.empty() ? fs::temp_directory_path() / "emloc_scale" : options.work;
  std::error_code ec;
  fs::create_directories(work_dir, ec);
  if (ec) throw std::runtime_error("cannot create " + work_dir.string() + ": " + ec.message());
  ScaleResults results;
  for (int n : options.nodes) {
    const fs::path map_path = PrepareMap(options, work_dir, n, err);
    const bool global = n > options.global_above;
    results.used_global[n] = global;
    for (const std::string& method : MethodsFor(options, global)) {
      const Json record = MeasureInChild(options, map_path, n, method, err);
      if (method == "emloc") results.emloc[n] = record;
      if (method == "exhaustive-global") results.exhaustive_global[n] = record;
      if (method == "exhaustive" || (method == "exhaustive-global" && global)) results.exhaustive[n] = record;
    }
  }
  std::string error;
  if (!tools::WriteJsonFile(options.json, ReportJson(options, results), &error)) throw std::runtime_error(error);
  out << "scale: wrote " << options.json.string() << "\n";
  return 0;
}

}  // namespace emloc::eval
