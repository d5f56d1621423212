#include "emloc/mapping/session_build.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <system_error>

#include "emloc/core/format.h"
#include "emloc/core/horizontal_frame.h"
#include "emloc/odometry/pdr.h"
#include "emloc/sensing/session_writer.h"
#include "emloc/sensing/trace_format.h"

namespace emloc::mapping {

namespace fs = std::filesystem;
using core::Num;

namespace {

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

// "folder/file.jpg" -> ("folder", "file.jpg"); no folder: ("", name).
std::pair<std::string, std::string> Split(const std::string& name) {
  const size_t slash = name.rfind('/');
  if (slash == std::string::npos) return {"", name};
  return {name.substr(0, slash), name.substr(slash + 1)};
}

// The trace with the second and later magnetometer samples and WiFi scans of one stamp dropped
// (a driver with a coarse clock can stamp two alike; FingerprintsFromSession needs strictly
// increasing stamps). The reader has sorted them; *dropped counts what went.
core::SensorTrace WithUniqueStamps(const core::SensorTrace& trace, size_t* dropped) {
  core::SensorTrace t = trace;
  const auto unique = [dropped](auto* records) {
    const size_t before = records->size();
    records->erase(std::unique(records->begin(), records->end(),
                               [](const auto& a, const auto& b) { return a.stamp_ns == b.stamp_ns; }),
                   records->end());
    *dropped += before - records->size();
  };
  unique(&t.magnetic);
  unique(&t.wifi);
  return t;
}

}  // namespace

fs::path SessionImageDir(const fs::path& dir) { return dir / sensing::kSessionImageDir; }

std::optional<SessionCamera> SessionColmapCamera(const std::vector<SessionInput>& sessions, std::string* why) {
  const core::RosCamera* first = nullptr;
  for (const SessionInput& s : sessions) {
    if (s.trace.camera_info.empty()) {
      SetError(why, s.dir.string() + " recorded no CameraInfo");
      return std::nullopt;
    }
    for (const core::CameraInfoSample& c : s.trace.camera_info) {
      if (first == nullptr) first = &c.camera;
      const core::RosCamera& a = *first;
      const core::RosCamera& b = c.camera;
      if (a.width != b.width || a.height != b.height || !std::equal(a.k, a.k + 9, b.k) ||
          a.distortion_model != b.distortion_model || a.d != b.d) {
        SetError(why, s.dir.string() + ": CameraInfo changes at " + std::to_string(c.stamp_ns) + " (size, K or distortion)");
        return std::nullopt;
      }
    }
  }
  if (first == nullptr) {
    SetError(why, "no session");
    return std::nullopt;
  }
  const core::RosCamera& c = *first;
  const double fx = c.k[0], fy = c.k[4], cx = c.k[2] + 0.5, cy = c.k[5] + 0.5;
  if (!std::isfinite(fx) || !std::isfinite(fy) || !std::isfinite(cx) || !std::isfinite(cy) || fx <= 0.0 || fy <= 0.0) {
    SetError(why, "CameraInfo K is not a camera (fx " + Num(fx) + ", fy " + Num(fy) + ")");
    return std::nullopt;
  }
  std::vector<double> d = c.d;
  for (double v : d) {
    if (!std::isfinite(v)) {
      SetError(why, "CameraInfo distortion is not finite");
      return std::nullopt;
    }
  }
  while (!d.empty() && d.back() == 0.0) d.pop_back();
  const auto list = [](const std::vector<double>& values) {
    std::string out;
    for (double v : values) {
      char text[32];  // the shortest text that reads back as v
      const auto end = std::to_chars(text, text + sizeof(text), v).ptr;
      out += (out.empty() ? "" : ",") + std::string(text, end);
    }
    return out;
  };
  SessionCamera camera;
  const bool square = fx == fy;
  if (!d.empty() && c.distortion_model != "plumb_bob") {
    SetError(why, "CameraInfo distortion model '" + c.distortion_model + "' has no COLMAP camera model here");
    return std::nullopt;
  }
  if (d.empty()) {
    camera.model = square ? "SIMPLE_PINHOLE" : "PINHOLE";
    camera.params = square ? list({fx, cx, cy}) : list({fx, fy, cx, cy});
  } else if (d.size() == 1 && square) {
    camera.model = "SIMPLE_RADIAL";
    camera.params = list({fx, cx, cy, d[0]});
  } else if (d.size() == 2 && square) {
    camera.model = "RADIAL";
    camera.params = list({fx, cx, cy, d[0], d[1]});
  } else if (d.size() <= 4) {
    d.resize(4, 0.0);
    camera.model = "OPENCV";
    camera.params = list({fx, fy, cx, cy, d[0], d[1], d[2], d[3]});
  } else {
    SetError(why, "CameraInfo plumb_bob k3 = " + Num(d[4]) + " has no COLMAP camera model here");
    return std::nullopt;
  }
  camera.detail = "the sessions' recorded CameraInfo, " + std::to_string(c.width) + "x" + std::to_string(c.height) +
                  ": " + camera.model + " " + camera.params;
  return camera;
}

SessionFrames FramesOfSession(const core::Map& map, const SessionInput& session, uint32_t trace_id) {
  SessionFrames frames;
  for (const core::Node& node : map.nodes) {
    if (trace_id != core::kInvalidId && node.trace_id != trace_id) continue;
    ++frames.nodes_of_trace;
    const auto it = session.stamp_of_image.find(fs::path(node.image_name).filename().string());
    if (it == session.stamp_of_image.end()) continue;
    frames.nodes.push_back(node);
    frames.stamps.push_back({node.node_id, it->second});
  }
  return frames;
}

odometry::PdrOptions DefaultSessionPdr() {
  odometry::PdrOptions pdr;
  pdr.step_length = odometry::IlcSite1F3StepLength();
  return pdr;
}

SessionFingerprintOptions DefaultSessionFingerprints() {
  SessionFingerprintOptions options;
  options.bridge_pdr = DefaultSessionPdr();
  return options;
}

bool LoadSession(const fs::path& dir, SessionInput* session, std::string* error) {
  SessionInput s;
  s.dir = dir;
  const fs::path trace_path = dir / sensing::kSessionTraceFile;
  std::error_code ec;
  if (!fs::exists(trace_path, ec)) {
    return SetError(error, dir.string() + ": not a recorded session (no " + sensing::kSessionTraceFile + ")");
  }
  std::string why;
  if (!sensing::ReadTraceFile(trace_path, &s.trace, &why)) return SetError(error, why);
  for (const core::ImageRef& image : s.trace.images) {
    const std::string file = fs::path(image.path).filename().string();
    const fs::path path = fs::path(image.path).is_absolute() ? fs::path(image.path) : dir / image.path;
    if (!fs::exists(path, ec)) {
      ++s.images_missing;
      continue;
    }
    s.stamp_of_image.emplace(file, image.stamp_ns);
  }
  if (s.stamp_of_image.empty()) {
    return SetError(error, trace_path.string() + ": names no image that is in " + SessionImageDir(dir).string() +
                               " (" + std::to_string(s.trace.images.size()) + " IMAGE records, " +
                               std::to_string(s.images_missing) + " missing)");
  }
  *session = std::move(s);
  return true;
}

std::optional<SessionScaleResult> FitSessionScale(const std::vector<ColmapModel>& models,
                                                  const std::vector<SessionInput>& sessions,
                                                  const SessionScaleOptions& options, const odometry::PdrOptions& pdr,
                                                  std::string* error) {
  // The fit is over one frame of reference: the model holding most session frames (the merged
  // model when the build joined them).
  double weight_sum = 0.0, weighted = 0.0;
  std::vector<std::string> parts;
  std::vector<std::string> failures;
  core::ScaleSource source = core::ScaleSource::kOdometry;
  bool any_pdr = false, any_odometry = false;
  for (const SessionInput& session : sessions) {
    std::vector<std::vector<StampedCameraCentre>> per_model(models.size());
    for (size_t k = 0; k < models.size(); ++k) {
      for (const auto& [id, image] : models[k].images) {
        const auto [folder, file] = Split(image.name);
        if (folder != session.folder) continue;
        const auto it = session.stamp_of_image.find(file);
        if (it == session.stamp_of_image.end()) continue;
        per_model[k].push_back({it->second, image.world_from_camera.translation});
      }
    }
    const auto best = std::max_element(per_model.begin(), per_model.end(),
                                       [](const auto& a, const auto& b) { return a.size() < b.size(); });
    if (best == per_model.end() || best->empty()) {
      failures.push_back(session.dir.string() + ": no registered frame");
      continue;
    }
    std::vector<StampedCameraCentre> cameras = *best;
    std::sort(cameras.begin(), cameras.end(),
              [](const StampedCameraCentre& a, const StampedCameraCentre& b) { return a.stamp_ns < b.stamp_ns; });
    std::string why;
    std::optional<SessionScale> fit;
    if (!session.trace.odometry.empty()) {
      fit = FitScaleToOdometry(cameras, session.trace.odometry, options, &why);
      any_odometry = any_odometry || fit.has_value();
    } else if (!session.trace.imu.empty()) {
      fit = FitScaleToSteps(cameras, odometry::RunPdr(session.trace, pdr), options, &why);
      any_pdr = any_pdr || fit.has_value();
    } else {
      why = "no odometry and no IMU";
    }
    if (!fit) {
      failures.push_back(session.dir.string() + ": " + why);
      continue;
    }
    const double sigma = std::max(fit->sigma, 1e-6 * fit->metres_per_unit);  // a zero-scatter fit
    weighted += fit->metres_per_unit / (sigma * sigma);
    weight_sum += 1.0 / (sigma * sigma);
    parts.push_back(session.dir.filename().string() + ": " + fit->source + " " + Num(fit->metres_per_unit) + " +- " +
                    Num(fit->sigma) + " m/unit over " + std::to_string(fit->windows_used) + "/" +
                    std::to_string(fit->windows_total) + " windows, " + std::to_string(cameras.size()) + " frames");
  }
  if (weight_sum <= 0.0) {
    SetError(error, "no session gives a metric scale (" +
                        (failures.empty() ? std::string("no session") : failures.front()) + ")");
    return std::nullopt;
  }
  if (any_pdr && !any_odometry) source = core::ScaleSource::kPdr;
  SessionScaleResult result;
  result.spec.source = source;
  result.spec.fitted_metres_per_unit = weighted / weight_sum;
  result.spec.fitted_sigma = std::sqrt(1.0 / weight_sum);
  std::string detail = Num(result.spec.fitted_metres_per_unit) + " +- " + Num(result.spec.fitted_sigma) +
                       " m per SfM unit (1 sigma, statistical only) from ";
  for (size_t i = 0; i < parts.size(); ++i) detail += (i ? "; " : "") + parts[i];
  for (const std::string& f : failures) detail += "; not used: " + f;
  result.detail = detail;
  return result;
}

bool AttachSessionFingerprints(core::Map* map, const std::vector<SessionInput>& sessions,
                               const SessionFingerprintOptions& options, SessionFingerprintSummary* summary,
                               std::string* error) {
  SessionFingerprintSummary total;
  if (map->metadata.units != "m") {
    return SetError(error, "measured fingerprints need a metric map (the session gave no scale)");
  }
  std::map<uint32_t, core::Fingerprint> measured;  // node id -> fingerprint
  std::vector<std::string> parts;
  for (const SessionInput& session : sessions) {
    uint32_t trace_id = core::kInvalidId;
    for (const core::Trace& t : map->traces) {
      if (t.name == session.folder) trace_id = t.trace_id;
    }
    if (trace_id == core::kInvalidId) continue;  // nothing of it registered
    const SessionFrames of = FramesOfSession(*map, session, trace_id);
    total.nodes += of.nodes_of_trace;
    total.nodes_without_stamp += of.nodes_of_trace - of.nodes.size();
    const std::vector<NodeStamp>& frames = of.stamps;
    if (frames.empty()) {
      return SetError(error, session.dir.string() + ": none of its " + std::to_string(of.nodes_of_trace) +
                                 " registered frames has an IMAGE record: its scans cannot be placed");
    }
    core::HorizontalFrame frame;
    std::string why;
    if (!core::EstimateHorizontalFrame(of.nodes, 1.0, &frame, &why)) {
      return SetError(error, session.dir.string() + ": floor frame: " + why);
    }
    size_t duplicates = 0;
    const core::SensorTrace trace = WithUniqueStamps(session.trace, &duplicates);
    total.duplicate_stamps += duplicates;
    const std::optional<SessionFingerprints> fps = FingerprintsFromSession(*map, frame, frames, trace, options, &why);
    if (!fps) return SetError(error, session.dir.string() + ": " + why);
    for (const core::Fingerprint& f : fps->fingerprints) measured[f.owner_id] = f;
    const SessionFingerprintStats& s = fps->stats;
    total.nodes_with_wifi += s.nodes_with_wifi;
    total.nodes_with_magnetic += s.nodes_with_magnetic;
    total.scans += s.scans;
    total.scans_attached += s.scans_attached;
    parts.push_back(session.dir.filename().string() + ": " + std::to_string(s.scans_attached) + "/" +
                    std::to_string(s.scans) + " WiFi scans attached (" + std::to_string(s.scans_outside_span) +
                    " outside the registered frames, " + std::to_string(s.scans_in_hole) + " in holes, " +
                    std::to_string(s.scans_bridged) + " placed on " + std::to_string(s.holes_bridged) +
                    " holes bridged along its odometry or PDR), " +
                    std::to_string(s.magnetic_placed) + "/" + std::to_string(s.magnetic_samples) +
                    " magnetometer samples placed" +
                    (duplicates ? ", " + std::to_string(duplicates) + " samples with a repeated stamp skipped" : ""));
  }
  // Replace the WiFi and magnetic parts of existing node fingerprints (keep their BoW).
  for (core::Fingerprint& existing : map->fingerprints) {
    if (existing.owner != core::FingerprintOwner::kNode) continue;
    auto it = measured.find(existing.owner_id);
    if (it == measured.end()) continue;
    existing.wifi = std::move(it->second.wifi);
    existing.magnetic = std::move(it->second.magnetic);
    existing.source = core::FingerprintSource::kMeasured;
    measured.erase(it);
  }
  for (auto& [id, f] : measured) {
    f.source = core::FingerprintSource::kMeasured;
    map->fingerprints.push_back(std::move(f));
  }
  for (core::Trace& t : map->traces) {
    for (const SessionInput& session : sessions) {
      if (t.name != session.folder) continue;
      t.has_wifi = !session.trace.wifi.empty();
      t.has_magnetic = !session.trace.magnetic.empty();
    }
  }
  map->metadata.fingerprint_settings = options.Settings();
  std::string detail = "MEASURED side channels: " + std::to_string(total.nodes_with_wifi) + " nodes with WiFi, " +
                       std::to_string(total.nodes_with_magnetic) + " with magnetic, of " +
                       std::to_string(total.nodes) + " session nodes (" + std::to_string(total.nodes_without_stamp) +
                       " without a stamp)";
  for (const std::string& p : parts) detail += "; " + p;
  total.detail = detail;
  map->metadata.provenance.source_traces.push_back(detail);
  if (summary) *summary = total;
  return true;
}

}  // namespace emloc::mapping
