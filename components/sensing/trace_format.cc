#include "emloc/sensing/trace_format.h"
#include "emloc/core/format.h"
#include "emloc/sensing/compressed_input.h"

#include <algorithm>
#include <cerrno>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <system_error>
#include <vector>

namespace emloc::sensing {

namespace {

constexpr const char* kMagic = "emloc-trace";

void Problem(core::TraceReadStats* stats, const std::string& source, size_t line, const std::string& what) {
  ++stats->malformed;
  if (stats->problems.size() < core::TraceReadStats::kMaxProblems) {
    stats->problems.push_back(source + ":" + std::to_string(line) + ": " + what);
  }
}

bool ParseInt64(const std::string& token, int64_t* value) {
  if (token.empty()) return false;
  errno = 0;
  char* end = nullptr;
  const long long v = std::strtoll(token.c_str(), &end, 10);
  if (errno != 0 || *end != '\0') return false;
  *value = v;
  return true;
}

bool ParseFiniteDouble(const std::string& token, double* value) {
  if (token.empty()) return false;
  char* end = nullptr;
  const double v = std::strtod(token.c_str(), &end);
  if (*end != '\0' || !std::isfinite(v)) return false;
  *value = v;
  return true;
}

std::vector<std::string> Split(const std::string& line) {
  std::vector<std::string> tokens;
  size_t i = 0;
  while (i < line.size()) {
    const size_t j = line.find(' ', i);
    tokens.push_back(line.substr(i, j == std::string::npos ? std::string::npos : j - i));
    if (j == std::string::npos) break;
    i = j + 1;
  }
  return tokens;
}

// The text after the first n fields (the last field may hold spaces: SSIDs, image paths).
std::string RestAfterFields(const std::string& line, const std::vector<std::string>& fields, size_t n) {
  size_t offset = 0;
  for (size_t i = 0; i < n && i < fields.size(); ++i) offset += fields[i].size() + 1;
  return offset < line.size() ? line.substr(offset) : "";
}

// Numbers fields[first, first + n) into out; false when any is missing or not finite.
bool Doubles(const std::vector<std::string>& fields, size_t first, size_t n, double* out) {
  if (fields.size() < first + n) return false;
  for (size_t i = 0; i < n; ++i) {
    if (!ParseFiniteDouble(fields[first + i], &out[i])) return false;
  }
  return true;
}

// Every double is written with 17 digits, so it reads back exactly.
std::string Number(double v) {
  if (!std::isfinite(v)) throw std::invalid_argument("trace format: non-finite value");
  return core::Num(v, 17);
}

std::string Mac(uint64_t bssid) {
  char buf[24];
  std::snprintf(buf, sizeof(buf), "%02x:%02x:%02x:%02x:%02x:%02x", unsigned((bssid >> 40) & 0xff),
                unsigned((bssid >> 32) & 0xff), unsigned((bssid >> 24) & 0xff), unsigned((bssid >> 16) & 0xff),
                unsigned((bssid >> 8) & 0xff), unsigned(bssid & 0xff));
  return buf;
}

}  // namespace

bool ParseTraceText(std::istream& in, const std::string& source_name, core::SensorTrace* trace, std::string* error) {
  core::SensorTrace t;
  core::TraceReadStats& stats = t.stats;
  std::string line;
  bool header = false;
  std::map<int64_t, size_t> scan_of_stamp;  // WIFI lines with one stamp form one scan
  while (std::getline(in, line)) {
    ++stats.lines;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    if (!header) {
      const auto f = Split(line);
      int64_t version = 0;
      if (f.size() != 2 || f[0] != kMagic || !ParseInt64(f[1], &version)) {
        if (error) *error = source_name + ":" + std::to_string(stats.lines) + ": not an emloc trace (no '" + kMagic +
                            " " + std::to_string(kTraceFormatVersion) + "' header)";
        return false;
      }
      if (version < kMinTraceFormatVersion || version > kTraceFormatVersion) {
        if (error) *error = source_name + ": trace format version " + std::to_string(version) + " (this build reads " +
                            std::to_string(kMinTraceFormatVersion) + " to " + std::to_string(kTraceFormatVersion) + ")";
        return false;
      }
      header = true;
      continue;
    }
    const auto f = Split(line);
    const std::string& kind = f[0];
    int64_t stamp = 0;
    if (f.size() < 2 || !ParseInt64(f[1], &stamp) || stamp < 0) {
      Problem(&stats, source_name, stats.lines, "bad or missing stamp_ns");
      continue;
    }
    double v[7];
    if (kind == "IMU") {
      // IMU stamp ax ay az gx gy gz [qw qx qy qz]
      if ((f.size() != 8 && f.size() != 12) || !Doubles(f, 2, 6, v)) {
        Problem(&stats, source_name, stats.lines, "IMU needs 6 finite values (+ optional quaternion)");
        continue;
      }
      core::ImuSample s;
      s.stamp_ns = stamp;
      s.linear_acceleration_mps2 = {v[0], v[1], v[2]};
      s.angular_velocity_radps = {v[3], v[4], v[5]};
      s.has_angular_velocity = true;
      if (f.size() == 12) {
        double q[4];
        if (!Doubles(f, 8, 4, q) || std::abs(std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) - 1.0) > 1e-3) {
          Problem(&stats, source_name, stats.lines, "IMU orientation is not a unit quaternion");
          continue;
        }
        s.world_from_device = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized();
      }
      t.imu.push_back(s);
    } else if (kind == "MAG") {
      if (f.size() != 5 || !Doubles(f, 2, 3, v)) {
        Problem(&stats, source_name, stats.lines, "MAG needs 3 finite values");
        continue;
      }
      t.magnetic.push_back({stamp, {v[0], v[1], v[2]}});
    } else if (kind == "WIFI") {
      // WIFI stamp bssid rssi_dbm frequency_mhz last_seen_ns [ssid (rest of the line)]
      int64_t freq = 0, last_seen = 0;
      const auto mac = f.size() >= 6 ? core::ParseMacAddress(f[2]) : std::nullopt;
      if (!mac || !ParseFiniteDouble(f[3], &v[0]) || !ParseInt64(f[4], &freq) || freq < 0 ||
          !ParseInt64(f[5], &last_seen)) {
        Problem(&stats, source_name, stats.lines, "WIFI needs bssid, rssi, frequency, last_seen");
        continue;
      }
      core::WifiObservation o;
      o.bssid = *mac;
      o.rssi_dbm = static_cast<float>(v[0]);
      o.frequency_mhz = static_cast<uint32_t>(freq);
      o.last_seen_ns = last_seen;
      if (f.size() > 6) o.ssid = RestAfterFields(line, f, 6);
      auto it = scan_of_stamp.find(stamp);
      if (it == scan_of_stamp.end()) {
        it = scan_of_stamp.emplace(stamp, t.wifi.size()).first;
        t.wifi.push_back({stamp, {}});
      }
      t.wifi[it->second].observations.push_back(std::move(o));
    } else if (kind == "IMAGE") {
      const std::string path = f.size() >= 3 ? RestAfterFields(line, f, 2) : "";
      if (path.empty()) {
        Problem(&stats, source_name, stats.lines, "IMAGE needs a path");
        continue;
      }
      t.images.push_back({stamp, path});
    } else if (kind == "ODOM") {
      // ODOM stamp x_m y_m yaw_rad [9 covariance values of (x, y, yaw), row-major]
      double c[9];
      if ((f.size() != 5 && f.size() != 14) || !Doubles(f, 2, 3, v) || (f.size() == 14 && !Doubles(f, 5, 9, c))) {
        Problem(&stats, source_name, stats.lines, "ODOM needs x, y, yaw (+ optional 9 covariance values), finite");
        continue;
      }
      core::OdometrySample o;
      o.stamp_ns = stamp;
      o.position_m = {v[0], v[1]};
      o.yaw_rad = v[2];
      if (f.size() == 14) {
        o.covariance = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(c);
        const double scale = std::max(1.0, o.covariance.cwiseAbs().maxCoeff());
        if ((o.covariance - o.covariance.transpose()).cwiseAbs().maxCoeff() > 1e-9 * scale ||
            (o.covariance.diagonal().array() < 0.0).any()) {
          Problem(&stats, source_name, stats.lines, "ODOM covariance must be symmetric with a diagonal >= 0");
          continue;
        }
      }
      t.odometry.push_back(o);
    } else if (kind == "GT") {
      if (f.size() != 4 || !Doubles(f, 2, 2, v)) {
        Problem(&stats, source_name, stats.lines, "GT needs 2 finite values");
        continue;
      }
      t.waypoints.push_back({stamp, {v[0], v[1]}});
    } else {
      ++stats.skipped_unknown;
      continue;
    }
    ++stats.records;
  }
  if (!header) {
    if (error) *error = source_name + ": empty file (no '" + kMagic + "' header)";
    return false;
  }
  auto by_stamp = [](const auto& a, const auto& b) { return a.stamp_ns < b.stamp_ns; };
  std::stable_sort(t.imu.begin(), t.imu.end(), by_stamp);
  std::stable_sort(t.magnetic.begin(), t.magnetic.end(), by_stamp);
  std::stable_sort(t.wifi.begin(), t.wifi.end(), by_stamp);
  std::stable_sort(t.images.begin(), t.images.end(), by_stamp);
  std::stable_sort(t.waypoints.begin(), t.waypoints.end(), by_stamp);
  std::stable_sort(t.odometry.begin(), t.odometry.end(), by_stamp);
  t.name = trace->name.empty() ? source_name : trace->name;
  *trace = std::move(t);
  return true;
}

bool ReadTraceFile(const std::filesystem::path& path, core::SensorTrace* trace, std::string* error) {
  CompressedInput input(path);
  if (!input.is_open()) {
    if (error) *error = path.string() + ": cannot open (" + input.open_error() + ")";
    return false;
  }
  core::SensorTrace parsed;
  if (!ParseTraceText(input.stream(), path.string(), &parsed, error)) return false;
  if (const std::string why = input.read_error(); !why.empty()) {
    if (error) *error = path.string() + ": " + why;
    return false;
  }
  *trace = std::move(parsed);
  return true;
}

void WriteTraceText(const core::SensorTrace& trace, std::ostream& out) {
  std::ostringstream o;
  o << kMagic << " " << kTraceFormatVersion << "\n";
  if (!trace.name.empty()) {
    if (trace.name.find('\n') != std::string::npos) throw std::invalid_argument("trace format: name with a newline");
    o << "# name " << trace.name << "\n";
  }
  for (const core::ImuSample& s : trace.imu) {
    o << "IMU " << s.stamp_ns;
    for (int i = 0; i < 3; ++i) o << " " << Number(s.linear_acceleration_mps2[i]);
    for (int i = 0; i < 3; ++i) o << " " << Number(s.has_angular_velocity ? s.angular_velocity_radps[i] : 0.0);
    if (s.world_from_device) {
      const Eigen::Quaterniond& q = *s.world_from_device;
      o << " " << Number(q.w()) << " " << Number(q.x()) << " " << Number(q.y()) << " " << Number(q.z());
    }
    o << "\n";
  }
  for (const core::MagneticSample& s : trace.magnetic) {
    o << "MAG " << s.stamp_ns;
    for (int i = 0; i < 3; ++i) o << " " << Number(s.field_ut[i]);
    o << "\n";
  }
  for (const core::WifiScan& scan : trace.wifi) {
    for (const core::WifiObservation& w : scan.observations) {
      if (w.ssid.find('\n') != std::string::npos) throw std::invalid_argument("trace format: SSID with a newline");
      o << "WIFI " << scan.stamp_ns << " " << Mac(w.bssid) << " " << Number(w.rssi_dbm) << " " << w.frequency_mhz
        << " " << w.last_seen_ns;
      if (!w.ssid.empty()) o << " " << w.ssid;
      o << "\n";
    }
  }
  for (const core::ImageRef& im : trace.images) {
    if (im.path.empty() || im.path.find('\n') != std::string::npos) {
      throw std::invalid_argument("trace format: empty image path or one with a newline");
    }
    o << "IMAGE " << im.stamp_ns << " " << im.path << "\n";
  }
  for (const core::Waypoint& w : trace.waypoints) {
    o << "GT " << w.stamp_ns << " " << Number(w.position_m.x()) << " " << Number(w.position_m.y()) << "\n";
  }
  for (const core::OdometrySample& d : trace.odometry) {
    o << "ODOM " << d.stamp_ns << " " << Number(d.position_m.x()) << " " << Number(d.position_m.y()) << " "
      << Number(d.yaw_rad);
    if (!d.covariance.isZero(0.0)) {
      for (int i = 0; i < 9; ++i) o << " " << Number(d.covariance(i / 3, i % 3));
    }
    o << "\n";
  }
  out << o.str();
}

bool WriteTraceFile(const core::SensorTrace& trace, const std::filesystem::path& path, std::string* error) {
  std::ostringstream text;
  try {
    WriteTraceText(trace, text);
  } catch (const std::invalid_argument& e) {
    if (error) *error = path.string() + ": " + e.what();
    return false;
  }
  const std::filesystem::path tmp = path.string() + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    const std::string s = text.str();
    f.write(s.data(), static_cast<std::streamsize>(s.size()));
    f.flush();
    if (!f) {
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      if (error) *error = path.string() + ": cannot write";
      return false;
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::filesystem::remove(tmp, ec);
    if (error) *error = path.string() + ": cannot rename into place";
    return false;
  }
  return true;
}

}  // namespace emloc::sensing
