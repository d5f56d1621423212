#include "emloc/sensing/ilc_reader.h"

#include "emloc/sensing/compressed_input.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <map>
#include <sstream>

namespace emloc::sensing {
namespace {

constexpr int64_t kNsPerMs = 1000000;
// Millisecond stamps whose nanoseconds fit in int64 (year 2262); larger ones are malformed.
constexpr int64_t kMaxStampMs = std::numeric_limits<int64_t>::max() / kNsPerMs;

// Splits on tabs; the ILC files are tab-separated (SSIDs may contain spaces).
std::vector<std::string> SplitTabs(const std::string& line) {
  std::vector<std::string> fields;
  size_t start = 0;
  while (true) {
    const size_t tab = line.find('\t', start);
    std::string field = line.substr(start, tab == std::string::npos ? std::string::npos : tab - start);
    if (!field.empty() && field.back() == '\r') field.pop_back();
    fields.push_back(std::move(field));
    if (tab == std::string::npos) break;
    start = tab + 1;
  }
  return fields;
}

bool ParseInt64(const std::string& text, int64_t* value) {
  if (text.empty()) return false;
  errno = 0;
  char* end = nullptr;
  const long long v = std::strtoll(text.c_str(), &end, 10);
  if (errno != 0 || end == text.c_str() || *end != '\0') return false;
  *value = v;
  return true;
}

bool ParseDouble(const std::string& text, double* value) {
  if (text.empty()) return false;
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (errno != 0 || end == text.c_str() || *end != '\0' || !std::isfinite(v)) return false;
  *value = v;
  return true;
}

bool ParseVector3(const std::vector<std::string>& f, Eigen::Vector3d* v) {
  if (f.size() < 5) return false;
  return ParseDouble(f[2], &v->x()) && ParseDouble(f[3], &v->y()) && ParseDouble(f[4], &v->z());
}

// Android rotation vector (x, y, z) = axis * sin(theta / 2); w is implied.
std::optional<Eigen::Quaterniond> RotationVectorToQuaternion(const Eigen::Vector3d& xyz) {
  const double s = xyz.squaredNorm();
  if (s > 1.0 + 1e-6) return std::nullopt;
  const double w = std::sqrt(std::max(0.0, 1.0 - s));
  Eigen::Quaterniond q(w, xyz.x(), xyz.y(), xyz.z());
  q.normalize();
  return q;
}

class Parser {
 public:
  Parser(const std::string& source, core::SensorTrace* trace) : source_(source), trace_(trace) {}

  void Line(const std::string& line) {
    ++line_number_;
    ++trace_->stats.lines;
    if (line.empty() || line[0] == '#') return;
    const std::vector<std::string> f = SplitTabs(line);
    int64_t stamp_ms = 0;
    if (f.size() < 2 || !ParseInt64(f[0], &stamp_ms) || stamp_ms < 0) {
      Malformed("expected 'timestamp_ms<TAB>TYPE ...'");
      return;
    }
    if (stamp_ms > kMaxStampMs) {
      Malformed("timestamp " + f[0] + " ms out of range");
      return;
    }
    const int64_t stamp_ns = stamp_ms * kNsPerMs;
    const std::string& type = f[1];
    if (type == "TYPE_ACCELEROMETER") {
      Eigen::Vector3d v;
      if (!ParseVector3(f, &v)) return Malformed("TYPE_ACCELEROMETER needs x y z");
      accel_[stamp_ns] = v;
    } else if (type == "TYPE_GYROSCOPE") {
      Eigen::Vector3d v;
      if (!ParseVector3(f, &v)) return Malformed("TYPE_GYROSCOPE needs x y z");
      gyro_[stamp_ns] = v;
    } else if (type == "TYPE_ROTATION_VECTOR") {
      Eigen::Vector3d v;
      if (!ParseVector3(f, &v)) return Malformed("TYPE_ROTATION_VECTOR needs x y z");
      const auto q = RotationVectorToQuaternion(v);
      if (!q) return Malformed("TYPE_ROTATION_VECTOR norm > 1");
      rotation_[stamp_ns] = *q;
    } else if (type == "TYPE_MAGNETIC_FIELD") {
      Eigen::Vector3d v;
      if (!ParseVector3(f, &v)) return Malformed("TYPE_MAGNETIC_FIELD needs x y z");
      trace_->magnetic.push_back({stamp_ns, v});
    } else if (type == "TYPE_WIFI") {
      WifiLine(stamp_ns, f);
      return;
    } else if (type == "TYPE_WAYPOINT") {
      double x = 0, y = 0;
      if (f.size() < 4 || !ParseDouble(f[2], &x) || !ParseDouble(f[3], &y)) {
        return Malformed("TYPE_WAYPOINT needs x y");
      }
      trace_->waypoints.push_back({stamp_ns, Eigen::Vector2d(x, y)});
    } else {
      ++trace_->stats.skipped_unknown;
      return;
    }
    ++trace_->stats.records;
  }

  void Finish() {
    // One IMU sample per accelerometer reading; the gyroscope and rotation
    // vector share its timestamp in these files, else the latest earlier one.
    trace_->imu.reserve(accel_.size());
    for (const auto& [stamp_ns, accel] : accel_) {
      core::ImuSample s;
      s.stamp_ns = stamp_ns;
      s.linear_acceleration_mps2 = accel;
      if (auto it = LatestAtOrBefore(gyro_, stamp_ns); it != gyro_.end()) {
        s.angular_velocity_radps = it->second;
        s.has_angular_velocity = true;
      }
      if (auto it = LatestAtOrBefore(rotation_, stamp_ns); it != rotation_.end()) {
        s.world_from_device = it->second;
      }
      trace_->imu.push_back(s);
    }
    auto by_stamp = [](const auto& a, const auto& b) { return a.stamp_ns < b.stamp_ns; };
    std::stable_sort(trace_->magnetic.begin(), trace_->magnetic.end(), by_stamp);
    std::stable_sort(trace_->waypoints.begin(), trace_->waypoints.end(), by_stamp);
    for (auto& [stamp_ns, scan] : scans_) trace_->wifi.push_back(std::move(scan));
  }

 private:
  template <typename Map>
  static typename Map::const_iterator LatestAtOrBefore(const Map& map, int64_t stamp_ns) {
    auto it = map.upper_bound(stamp_ns);
    if (it == map.begin()) return map.end();
    return std::prev(it);
  }

  void WifiLine(int64_t stamp_ns, const std::vector<std::string>& f) {
    // timestamp TYPE_WIFI ssid bssid rssi frequency last_seen_timestamp
    if (f.size() < 6) return Malformed("TYPE_WIFI needs ssid bssid rssi frequency [last_seen]");
    const auto bssid = core::ParseMacAddress(f[3]);
    double rssi = 0, freq = 0;
    if (!bssid) return Malformed("TYPE_WIFI: bad BSSID '" + f[3] + "'");
    if (!ParseDouble(f[4], &rssi) || rssi < -150.0 || rssi > 0.0) {
      return Malformed("TYPE_WIFI: bad RSSI '" + f[4] + "'");
    }
    // uint32 MHz (the cast of anything larger is undefined).
    if (!ParseDouble(f[5], &freq) || freq < 0.0 || freq > std::numeric_limits<uint32_t>::max()) {
      return Malformed("TYPE_WIFI: bad frequency");
    }
    int64_t last_seen_ms = stamp_ns / kNsPerMs;
    if (f.size() >= 7 && (!ParseInt64(f[6], &last_seen_ms) || last_seen_ms < -kMaxStampMs ||
                          last_seen_ms > kMaxStampMs)) {
      return Malformed("TYPE_WIFI: bad last_seen_timestamp");
    }
    core::WifiScan& scan = scans_[stamp_ns];
    scan.stamp_ns = stamp_ns;
    scan.observations.push_back({*bssid, f[2], static_cast<float>(rssi),
                                 static_cast<uint32_t>(freq), last_seen_ms * kNsPerMs});
    ++trace_->stats.records;
  }

  void Malformed(const std::string& reason) {
    ++trace_->stats.malformed;
    if (trace_->stats.problems.size() < core::TraceReadStats::kMaxProblems) {
      trace_->stats.problems.push_back(source_ + ":" + std::to_string(line_number_) + ": " + reason);
    }
  }

  std::string source_;
  core::SensorTrace* trace_;
  size_t line_number_ = 0;
  std::map<int64_t, Eigen::Vector3d> accel_, gyro_;
  std::map<int64_t, Eigen::Quaterniond> rotation_;
  std::map<int64_t, core::WifiScan> scans_;
};

}  // namespace

void ParseIlcPathText(std::istream& in, const std::string& source_name, core::SensorTrace* trace) {
  Parser parser(source_name, trace);
  std::string line;
  while (std::getline(in, line)) parser.Line(line);
  parser.Finish();
}

bool ReadIlcPathFile(const std::filesystem::path& path, core::SensorTrace* trace, std::string* error) {
  CompressedInput input(path);
  if (!input.is_open()) {
    *error = path.string() + ": cannot open (" + input.open_error() + ")";
    return false;
  }
  core::SensorTrace parsed;
  parsed.name = path.filename().string();
  for (const std::string& suffix : {std::string(".gz"), std::string(".txt")}) {
    if (parsed.name.size() > suffix.size() &&
        parsed.name.compare(parsed.name.size() - suffix.size(), suffix.size(), suffix) == 0) {
      parsed.name.resize(parsed.name.size() - suffix.size());
    }
  }
  ParseIlcPathText(input.stream(), path.string(), &parsed);
  if (const std::string why = input.read_error(); !why.empty()) {
    *error = path.string() + ": " + why;
    return false;
  }
  *trace = std::move(parsed);
  return true;
}

}  // namespace emloc::sensing
