#include "emloc/sensing/session_writer.h"

#include <algorithm>
#include <cmath>
#include <system_error>

#include "emloc/core/file_util.h"

namespace emloc::sensing {

namespace fs = std::filesystem;

const char* SessionStreamName(SessionStream stream) {
  switch (stream) {
    case SessionStream::kImu: return "imu";
    case SessionStream::kMagnetic: return "magnetic";
    case SessionStream::kWifi: return "wifi";
    case SessionStream::kImage: return "images";
    case SessionStream::kCameraInfo: return "camera_info";
    case SessionStream::kOdometry: return "odometry";
    case SessionStream::kGroundTruth: return "ground_truth";
  }
  return "?";
}

double IntervalHistogram::BinLowerNs(int bin) {
  return std::pow(10.0, kMinLog10Ns + static_cast<double>(bin) / kBinsPerDecade);
}

void IntervalHistogram::Add(int64_t interval_ns) {
  const double v = std::max<double>(1.0, static_cast<double>(interval_ns));
  const int bin = static_cast<int>(std::floor((std::log10(v) - kMinLog10Ns) * kBinsPerDecade));
  ++bins_[static_cast<size_t>(std::clamp(bin, 0, kBins - 1))];
  ++count_;
}

double IntervalHistogram::MedianSeconds() const {
  if (count_ == 0) return 0.0;
  uint64_t seen = 0;
  for (int b = 0; b < kBins; ++b) {
    seen += bins_[static_cast<size_t>(b)];
    if (2 * seen >= count_) return std::sqrt(BinLowerNs(b) * BinLowerNs(b + 1)) * 1e-9;
  }
  return 0.0;
}

uint64_t IntervalHistogram::CountAbove(double factor) const {
  if (count_ == 0) return 0;
  const double bound_ns = factor * MedianSeconds() * 1e9;
  uint64_t n = 0;
  for (int b = 0; b < kBins; ++b) {
    if (BinLowerNs(b) >= bound_ns) n += bins_[static_cast<size_t>(b)];
  }
  return n;
}

SessionWriter::SessionWriter(fs::path dir, std::unique_ptr<TraceAppender> trace, const SessionWriterOptions& options)
    : dir_(std::move(dir)), options_(options), trace_(std::move(trace)) {}

SessionWriter::~SessionWriter() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (trace_) {
    std::string ignored;
    trace_->Close(&ignored);
  }
}

std::unique_ptr<SessionWriter> SessionWriter::Create(const fs::path& dir, const std::string& name,
                                                     const SessionWriterOptions& options, std::string* error) {
  std::error_code ec;
  if (fs::exists(dir / kSessionTraceFile, ec)) {
    if (error) *error = dir.string() + ": already holds a recorded session (" + kSessionTraceFile + "); choose another folder";
    return nullptr;
  }
  fs::create_directories(dir / kSessionImageDir, ec);
  if (ec) {
    if (error) *error = dir.string() + ": cannot create the session folder (" + ec.message() + ")";
    return nullptr;
  }
  auto trace = TraceAppender::Create(dir / kSessionTraceFile, name, error);
  if (!trace) return nullptr;
  return std::unique_ptr<SessionWriter>(new SessionWriter(dir, std::move(trace), options));
}

void SessionWriter::Count(SessionStream stream, int64_t stamp_ns) {
  StreamState& s = streams_[static_cast<size_t>(stream)];
  StreamSummary& m = s.summary;
  if (m.recorded == 0) {
    m.first_ns = m.last_ns = stamp_ns;
  } else {
    if (stamp_ns < s.previous_ns) {
      ++m.out_of_order;
    } else {
      const int64_t interval = stamp_ns - s.previous_ns;
      s.intervals.Add(interval);
      m.max_gap_ns = std::max(m.max_gap_ns, interval);
    }
    m.first_ns = std::min(m.first_ns, stamp_ns);
    m.last_ns = std::max(m.last_ns, stamp_ns);
  }
  s.previous_ns = stamp_ns;
  ++m.recorded;
}

bool SessionWriter::MakeRoom() {
  if (!trace_) return false;
  if (trace_->buffered_bytes() < options_.max_buffer_bytes) return true;
  std::string error;
  if (trace_->Flush(&error)) return true;
  ++flush_failures_;
  last_flush_error_ = error;
  return false;
}

template <typename Record>
bool SessionWriter::AddRecord(SessionStream stream, int64_t stamp_ns, const Record& record) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!MakeRoom() || !trace_->Add(record)) {
    ++streams_[static_cast<size_t>(stream)].summary.dropped;
    return false;
  }
  Count(stream, stamp_ns);
  return true;
}

bool SessionWriter::Add(const core::ImuSample& s) { return AddRecord(SessionStream::kImu, s.stamp_ns, s); }
bool SessionWriter::Add(const core::MagneticSample& s) { return AddRecord(SessionStream::kMagnetic, s.stamp_ns, s); }
bool SessionWriter::Add(const core::WifiScan& s) { return AddRecord(SessionStream::kWifi, s.stamp_ns, s); }
bool SessionWriter::Add(const core::Waypoint& s) { return AddRecord(SessionStream::kGroundTruth, s.stamp_ns, s); }
bool SessionWriter::Add(const core::OdometrySample& s) { return AddRecord(SessionStream::kOdometry, s.stamp_ns, s); }
bool SessionWriter::Add(const core::CameraInfoSample& s) { return AddRecord(SessionStream::kCameraInfo, s.stamp_ns, s); }

bool SessionWriter::AddImage(int64_t stamp_ns, const uint8_t* data, size_t size, std::string* why) {
  const auto dropped = [&](const std::string& reason) {
    std::lock_guard<std::mutex> lock(mutex_);
    ++streams_[static_cast<size_t>(SessionStream::kImage)].summary.dropped;
    if (why) *why = reason;
    return false;
  };
  const bool jpeg = size >= 3 && data[0] == 0xff && data[1] == 0xd8 && data[2] == 0xff;
  const bool png = size >= 8 && data[0] == 0x89 && data[1] == 'P' && data[2] == 'N' && data[3] == 'G';
  if (!jpeg && !png) return dropped("not a JPEG or PNG image (" + std::to_string(size) + " bytes)");
  if (stamp_ns < 0) return dropped("negative stamp");
  // The file is written outside the lock (other streams keep recording); a second frame with
  // the same stamp gets a suffix.
  const std::string ext = jpeg ? ".jpg" : ".png";
  std::string relative;
  std::error_code ec;
  for (int n = 0;; ++n) {
    relative = std::string(kSessionImageDir) + "/" + std::to_string(stamp_ns) + (n ? "_" + std::to_string(n) : "") + ext;
    if (!fs::exists(dir_ / relative, ec)) break;
    if (n > 1000) return dropped("too many frames with stamp " + std::to_string(stamp_ns));
  }
  std::string error;
  if (!core::WriteFileAtomically(dir_ / relative, std::string(reinterpret_cast<const char*>(data), size), &error)) {
    return dropped(error);
  }
  if (!AddRecord(SessionStream::kImage, stamp_ns, core::ImageRef{stamp_ns, relative})) {
    fs::remove(dir_ / relative, ec);  // no record names it: not part of the session
    if (why) *why = "the trace would not take its record";
    return false;
  }
  return true;
}

void SessionWriter::SetInvalid(SessionStream stream, uint64_t count) {
  std::lock_guard<std::mutex> lock(mutex_);
  streams_[static_cast<size_t>(stream)].summary.invalid = count;
}

bool SessionWriter::Flush(std::string* error) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!trace_) {
    if (error) *error = dir_.string() + ": the session is finished";
    return false;
  }
  if (trace_->Flush(error)) return true;
  ++flush_failures_;
  if (error) last_flush_error_ = *error;
  return false;
}

bool SessionWriter::Finish(const core::Json& extra, std::string* error) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!trace_) {
    if (error) *error = dir_.string() + ": the session is already finished";
    return false;
  }
  const bool closed = trace_->Close(error);
  if (!closed) {
    ++flush_failures_;
    if (error) last_flush_error_ = *error;
  }
  trace_.reset();
  core::Json summary = extra.is_object() ? extra : core::Json::object();
  const core::Json streams = SummaryJsonLocked();
  for (const auto& item : streams.items()) summary[item.key()] = item.value();
  std::string write_error;
  if (!core::WriteJsonFile(dir_ / kSessionSummaryFile, summary, &write_error)) {
    if (error) *error = write_error;
    return false;
  }
  return closed;
}

StreamSummary SessionWriter::SummaryLocked(SessionStream stream) const {
  const StreamState& s = streams_[static_cast<size_t>(stream)];
  StreamSummary m = s.summary;
  m.median_interval_s = s.intervals.MedianSeconds();
  m.gaps = s.intervals.CountAbove(StreamSummary::kGapFactor);
  return m;
}

StreamSummary SessionWriter::Summary(SessionStream stream) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return SummaryLocked(stream);
}

core::Json SessionWriter::SummaryJson() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return SummaryJsonLocked();
}

core::Json SessionWriter::SummaryJsonLocked() const {
  core::Json streams = core::Json::object();
  uint64_t records = 0, dropped = 0, invalid = 0;
  for (size_t i = 0; i < kNumSessionStreams; ++i) {
    const auto stream = static_cast<SessionStream>(i);
    const StreamSummary m = SummaryLocked(stream);
    records += m.recorded;
    dropped += m.dropped;
    invalid += m.invalid;
    if (m.recorded == 0 && m.dropped == 0 && m.invalid == 0) continue;
    core::Json j;
    j["recorded"] = m.recorded;
    j["first_stamp_ns"] = m.first_ns;
    j["last_stamp_ns"] = m.last_ns;
    j["median_interval_s"] = core::Real(m.median_interval_s);
    j["max_gap_s"] = core::Real(static_cast<double>(m.max_gap_ns) * 1e-9);
    j["gaps"] = m.gaps;
    j["out_of_order"] = m.out_of_order;
    j["dropped"] = m.dropped;
    j["invalid"] = m.invalid;
    streams[SessionStreamName(stream)] = j;
  }
  core::Json j;
  j["trace"] = kSessionTraceFile;
  j["trace_format_version"] = kTraceFormatVersion;
  j["records"] = records;
  j["dropped"] = dropped;
  j["invalid"] = invalid;
  j["gap_definition"] = "an interval longer than 4 x the stream's median interval (histogram bins 4.7 % wide)";
  j["flush_failures"] = flush_failures_;
  if (!last_flush_error_.empty()) j["last_flush_error"] = last_flush_error_;
  j["streams"] = streams;
  return j;
}

}  // namespace emloc::sensing
