#include "emloc/sensing/trace_format.h"
#include "emloc/core/format.h"
#include "emloc/sensing/compressed_input.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cinttypes>
#include <cmath>
#include <cstring>
#include <cstdint>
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
// CAMINFO's distortion model field when the camera gave none.
constexpr const char* kNoDistortionModel = "-";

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
    // getline stops at the end of the input without a newline only on the last line: a record
    // there may have been cut off mid-number by a crash while it was appended (a shorter number
    // still parses), so it is skipped.
    const bool unterminated = in.eof();
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    if (unterminated && header) {
      Problem(&stats, source_name, stats.lines, "the last line has no newline (cut off?); skipped");
      continue;
    }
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
    } else if (kind == "CAMINFO") {
      // CAMINFO stamp width height k0..k8 distortion_model [d...]
      int64_t width = 0, height = 0;
      core::CameraInfoSample c;
      c.stamp_ns = stamp;
      c.camera.d.resize(f.size() >= 14 ? f.size() - 14 : 0);
      if (f.size() < 14 || !ParseInt64(f[2], &width) || !ParseInt64(f[3], &height) || width < 0 ||
          height < 0 || width > UINT32_MAX || height > UINT32_MAX || !Doubles(f, 4, 9, c.camera.k) ||
          f[13].empty() || !Doubles(f, 14, c.camera.d.size(), c.camera.d.data())) {
        Problem(&stats, source_name, stats.lines,
                "CAMINFO needs width, height, 9 finite K values, a distortion model and finite coefficients");
        continue;
      }
      c.camera.width = static_cast<uint32_t>(width);
      c.camera.height = static_cast<uint32_t>(height);
      c.camera.distortion_model = f[13] == kNoDistortionModel ? "" : f[13];
      t.camera_info.push_back(std::move(c));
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
  std::stable_sort(t.camera_info.begin(), t.camera_info.end(), by_stamp);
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

namespace {

// One record (a scan: one line per access point) as text lines appended to *o. Throws
// std::invalid_argument for a value the format cannot hold.
void AppendLines(const core::ImuSample& s, std::string* o) {
  std::string line = "IMU " + std::to_string(s.stamp_ns);
  for (int i = 0; i < 3; ++i) line += " " + Number(s.linear_acceleration_mps2[i]);
  for (int i = 0; i < 3; ++i) line += " " + Number(s.has_angular_velocity ? s.angular_velocity_radps[i] : 0.0);
  if (s.world_from_device) {
    const Eigen::Quaterniond& q = *s.world_from_device;
    line += " " + Number(q.w()) + " " + Number(q.x()) + " " + Number(q.y()) + " " + Number(q.z());
  }
  *o += line + "\n";
}

void AppendLines(const core::MagneticSample& s, std::string* o) {
  std::string line = "MAG " + std::to_string(s.stamp_ns);
  for (int i = 0; i < 3; ++i) line += " " + Number(s.field_ut[i]);
  *o += line + "\n";
}

void AppendLines(const core::WifiScan& scan, std::string* o) {
  std::string lines;
  for (const core::WifiObservation& w : scan.observations) {
    if (w.ssid.find('\n') != std::string::npos) throw std::invalid_argument("trace format: SSID with a newline");
    lines += "WIFI " + std::to_string(scan.stamp_ns) + " " + Mac(w.bssid) + " " + Number(w.rssi_dbm) + " " +
             std::to_string(w.frequency_mhz) + " " + std::to_string(w.last_seen_ns);
    if (!w.ssid.empty()) lines += " " + w.ssid;
    lines += "\n";
  }
  *o += lines;
}

void AppendLines(const core::ImageRef& im, std::string* o) {
  if (im.path.empty() || im.path.find('\n') != std::string::npos) {
    throw std::invalid_argument("trace format: empty image path or one with a newline");
  }
  *o += "IMAGE " + std::to_string(im.stamp_ns) + " " + im.path + "\n";
}

void AppendLines(const core::Waypoint& w, std::string* o) {
  *o += "GT " + std::to_string(w.stamp_ns) + " " + Number(w.position_m.x()) + " " + Number(w.position_m.y()) + "\n";
}

void AppendLines(const core::OdometrySample& d, std::string* o) {
  std::string line = "ODOM " + std::to_string(d.stamp_ns) + " " + Number(d.position_m.x()) + " " +
                     Number(d.position_m.y()) + " " + Number(d.yaw_rad);
  if (!d.covariance.isZero(0.0)) {
    for (int i = 0; i < 9; ++i) line += " " + Number(d.covariance(i / 3, i % 3));
  }
  *o += line + "\n";
}

void AppendLines(const core::CameraInfoSample& c, std::string* o) {
  const std::string& model = c.camera.distortion_model;
  if (model.find_first_of(" \n\r\t") != std::string::npos || model == kNoDistortionModel) {
    throw std::invalid_argument("trace format: a distortion model name with white space, or '-'");
  }
  std::string line = "CAMINFO " + std::to_string(c.stamp_ns) + " " + std::to_string(c.camera.width) + " " +
                     std::to_string(c.camera.height);
  for (double k : c.camera.k) line += " " + Number(k);
  line += " " + (model.empty() ? std::string(kNoDistortionModel) : model);
  for (double d : c.camera.d) line += " " + Number(d);
  *o += line + "\n";
}

template <typename Record>
void AppendAll(const std::vector<Record>& records, std::string* o) {
  for (const Record& r : records) AppendLines(r, o);
}

}  // namespace

void WriteTraceText(const core::SensorTrace& trace, std::ostream& out) {
  std::string o = std::string(kMagic) + " " + std::to_string(kTraceFormatVersion) + "\n";
  if (!trace.name.empty()) {
    if (trace.name.find('\n') != std::string::npos) throw std::invalid_argument("trace format: name with a newline");
    o += "# name " + trace.name + "\n";
  }
  AppendAll(trace.imu, &o);
  AppendAll(trace.magnetic, &o);
  AppendAll(trace.wifi, &o);
  AppendAll(trace.images, &o);
  AppendAll(trace.waypoints, &o);
  AppendAll(trace.odometry, &o);
  AppendAll(trace.camera_info, &o);
  out << o;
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

std::unique_ptr<TraceAppender> TraceAppender::Create(const std::filesystem::path& path, const std::string& name,
                                                    std::string* error) {
  if (name.find('\n') != std::string::npos) {
    if (error) *error = path.string() + ": a trace name with a newline";
    return nullptr;
  }
  // O_EXCL: never append to, or truncate, a file that exists (an earlier session).
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) {
    if (error) *error = path.string() + ": cannot create (" + std::strerror(errno) + ")";
    return nullptr;
  }
  std::unique_ptr<TraceAppender> appender(new TraceAppender(path, fd));
  appender->buffer_ = std::string(kMagic) + " " + std::to_string(kTraceFormatVersion) + "\n";
  if (!name.empty()) appender->buffer_ += "# name " + name + "\n";
  if (!appender->Flush(error)) return nullptr;
  return appender;
}

TraceAppender::~TraceAppender() {
  std::string ignored;
  Close(&ignored);
}

template <typename Record>
bool TraceAppender::AddRecord(const Record& record) {
  const size_t before = buffer_.size();
  try {
    AppendLines(record, &buffer_);
  } catch (const std::invalid_argument&) {
    buffer_.resize(before);  // nothing of the record
    ++rejected_;
    return false;
  }
  ++buffered_records_;
  return true;
}

bool TraceAppender::Add(const core::ImuSample& s) { return AddRecord(s); }
bool TraceAppender::Add(const core::MagneticSample& s) { return AddRecord(s); }
bool TraceAppender::Add(const core::WifiScan& s) { return AddRecord(s); }
bool TraceAppender::Add(const core::ImageRef& s) { return AddRecord(s); }
bool TraceAppender::Add(const core::Waypoint& s) { return AddRecord(s); }
bool TraceAppender::Add(const core::OdometrySample& s) { return AddRecord(s); }
bool TraceAppender::Add(const core::CameraInfoSample& s) { return AddRecord(s); }

bool TraceAppender::Flush(std::string* error) {
  if (fd_ < 0) {
    if (error) *error = path_.string() + ": closed";
    return false;
  }
  size_t written = 0;
  while (written < buffer_.size()) {
    const ssize_t n = ::write(fd_, buffer_.data() + written, buffer_.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      // What was written stays (whole lines end up in the file only with their newline; a cut
      // line is the reader's "no newline" case); the rest stays buffered for the next try.
      buffer_.erase(0, written);
      if (error) *error = path_.string() + ": cannot write (" + std::strerror(errno) + ")";
      return false;
    }
    written += static_cast<size_t>(n);
  }
  buffer_.clear();
  flushed_records_ += buffered_records_;
  buffered_records_ = 0;
  if (::fdatasync(fd_) != 0) {
    if (error) *error = path_.string() + ": cannot sync (" + std::strerror(errno) + ")";
    return false;
  }
  return true;
}

bool TraceAppender::Close(std::string* error) {
  if (fd_ < 0) return true;
  const bool flushed = Flush(error);
  const bool closed = ::close(fd_) == 0;
  fd_ = -1;
  if (!closed && flushed && error) *error = path_.string() + ": cannot close";
  return flushed && closed;
}

}  // namespace emloc::sensing
