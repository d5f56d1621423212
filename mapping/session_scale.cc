#include "emloc/mapping/session_scale.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <utility>

#include "emloc/core/statistics.h"

namespace emloc::mapping {

namespace {

constexpr const char* kOdometrySource = "wheel_odometry";
constexpr const char* kStepsSource = "pdr_steps";
// 1.4826 MAD is the standard deviation of a Gaussian.
constexpr double kMadToSigma = 1.4826;
// Noiseless windows have a MAD of 0; their ratios still differ by rounding. Gate at least this
// (relative) far from the median, far below any sensor's noise.
constexpr double kMinRelativeGate = 1e-9;
constexpr double kMaxLag1Correlation = 0.9;

bool Fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  return false;
}

std::string Number(double v) {
  std::ostringstream s;
  s.precision(4);
  s << v;
  return s.str();
}

// The reference stream as a piecewise-linear function of time: cumulative distance and, for
// odometry, position in the odometry frame.
struct ReferenceTrack {
  const char* source = "";
  const char* what = "";  // "odometry" / "steps", for messages
  std::vector<int64_t> stamps_ns;
  std::vector<double> distance_m;
  std::vector<Eigen::Vector2d> position_m;  // empty for steps

  struct Sample {
    double distance_m = 0.0;
    Eigen::Vector2d position_m = Eigen::Vector2d::Zero();
  };
  // Stamps within [front, back] only.
  Sample At(int64_t stamp_ns) const {
    const auto it = std::upper_bound(stamps_ns.begin(), stamps_ns.end(), stamp_ns);
    const size_t j = std::min(static_cast<size_t>(it - stamps_ns.begin()), stamps_ns.size() - 1);
    const size_t i = j == 0 ? 0 : j - 1;
    const double span = static_cast<double>(stamps_ns[j] - stamps_ns[i]);
    const double u = span > 0.0 ? std::clamp(static_cast<double>(stamp_ns - stamps_ns[i]) / span, 0.0, 1.0) : 1.0;
    Sample s;
    s.distance_m = distance_m[i] + u * (distance_m[j] - distance_m[i]);
    if (!position_m.empty()) s.position_m = position_m[i] + u * (position_m[j] - position_m[i]);
    return s;
  }
};

std::optional<ReferenceTrack> TrackFromOdometry(const std::vector<core::OdometrySample>& odometry,
                                                std::string* error) {
  if (odometry.size() < 2) {
    Fail(error, "need at least 2 odometry samples, got " + std::to_string(odometry.size()));
    return std::nullopt;
  }
  ReferenceTrack track;
  track.source = kOdometrySource;
  track.what = "odometry";
  for (size_t k = 0; k < odometry.size(); ++k) {
    const core::OdometrySample& o = odometry[k];
    if (!o.position_m.allFinite()) {
      Fail(error, "odometry sample " + std::to_string(k) + ": position is not finite (NaN or Inf)");
      return std::nullopt;
    }
    if (k > 0 && o.stamp_ns <= odometry[k - 1].stamp_ns) {
      Fail(error, "odometry sample " + std::to_string(k) + ": stamp " + std::to_string(o.stamp_ns) +
                      " is not after the previous one (" + std::to_string(odometry[k - 1].stamp_ns) +
                      "): odometry must be in time order without duplicate stamps");
      return std::nullopt;
    }
    track.stamps_ns.push_back(o.stamp_ns);
    track.position_m.push_back(o.position_m);
    track.distance_m.push_back(k == 0 ? 0.0 : track.distance_m.back() + (o.position_m - odometry[k - 1].position_m).norm());
  }
  return track;
}

std::optional<ReferenceTrack> TrackFromSteps(const std::vector<odometry::PdrStep>& steps, std::string* error) {
  if (steps.empty()) {
    Fail(error, "no steps");
    return std::nullopt;
  }
  ReferenceTrack track;
  track.source = kStepsSource;
  track.what = "steps";
  double total = 0.0;
  for (size_t k = 0; k < steps.size(); ++k) {
    const odometry::PdrStep& s = steps[k];
    const int64_t stamp = s.event.stamp_ns;
    if (!std::isfinite(s.length_m) || s.length_m < 0.0) {
      Fail(error, "step " + std::to_string(k) + ": length " + Number(s.length_m) + " m is not finite and >= 0");
      return std::nullopt;
    }
    if (!std::isfinite(s.event.frequency_hz) || s.event.frequency_hz <= 0.0) {
      Fail(error, "step " + std::to_string(k) + ": frequency " + Number(s.event.frequency_hz) +
                      " Hz is not finite and > 0");
      return std::nullopt;
    }
    if (k > 0 && stamp <= steps[k - 1].event.stamp_ns) {
      Fail(error, "step " + std::to_string(k) + ": stamp " + std::to_string(stamp) +
                      " is not after the previous one (" + std::to_string(steps[k - 1].event.stamp_ns) +
                      "): steps must be in time order without duplicate stamps");
      return std::nullopt;
    }
    // The step's interval: from the previous step of its walk, or one step period for a first step.
    const int64_t period_ns = static_cast<int64_t>(std::llround(1e9 / s.event.frequency_hz));
    int64_t start = (!s.event.first_of_walk && s.event.prev_stamp_ns > 0) ? s.event.prev_stamp_ns : stamp - period_ns;
    if (k > 0) start = std::max(start, steps[k - 1].event.stamp_ns);
    start = std::min(start, stamp - 1);
    if (track.stamps_ns.empty() || start > track.stamps_ns.back()) {
      track.stamps_ns.push_back(start);  // standing until the step begins
      track.distance_m.push_back(total);
    }
    total += s.length_m;
    track.stamps_ns.push_back(stamp);
    track.distance_m.push_back(total);
  }
  return track;
}

std::optional<SessionScale> Fit(const std::vector<StampedCameraCentre>& cameras, const ReferenceTrack& track,
                                const SessionScaleOptions& options, std::string* error) {
  SessionScale out;
  out.source = track.source;
  out.frames = cameras.size();
  if (cameras.size() < 2) {
    Fail(error, "need at least 2 registered frames, got " + std::to_string(cameras.size()));
    return std::nullopt;
  }
  for (size_t i = 0; i < cameras.size(); ++i) {
    if (!cameras[i].centre_in_model.allFinite()) {
      Fail(error, "frame " + std::to_string(i) + " (stamp " + std::to_string(cameras[i].stamp_ns) +
                      "): camera centre is not finite (NaN or Inf)");
      return std::nullopt;
    }
  }
  std::vector<StampedCameraCentre> frames = cameras;
  std::stable_sort(frames.begin(), frames.end(),
                   [](const StampedCameraCentre& a, const StampedCameraCentre& b) { return a.stamp_ns < b.stamp_ns; });
  for (size_t i = 1; i < frames.size(); ++i) {
    if (frames[i].stamp_ns == frames[i - 1].stamp_ns) {
      Fail(error, "two registered frames share the stamp " + std::to_string(frames[i].stamp_ns));
      return std::nullopt;
    }
  }
  const int64_t first = track.stamps_ns.front(), last = track.stamps_ns.back();
  std::vector<StampedCameraCentre> inside;
  for (const StampedCameraCentre& f : frames) {
    if (f.stamp_ns >= first && f.stamp_ns <= last) inside.push_back(f);
  }
  out.frames_outside_reference = frames.size() - inside.size();
  if (inside.size() < 2) {
    Fail(error, std::to_string(inside.size()) + " of " + std::to_string(frames.size()) +
                    " registered frames lie in the " + track.what + "'s time span [" + std::to_string(first) + ", " +
                    std::to_string(last) + "] ns (frames span [" + std::to_string(frames.front().stamp_ns) + ", " +
                    std::to_string(frames.back().stamp_ns) + "]): need at least 2 (same clock?)");
    return std::nullopt;
  }

  // Camera centres, projected on the horizontal plane when the model's up is known.
  std::optional<Eigen::Vector3d> up;
  if (options.up_in_model) up = options.up_in_model->normalized();
  std::vector<Eigen::Vector3d> centre;
  std::vector<ReferenceTrack::Sample> ref;
  for (const StampedCameraCentre& f : inside) {
    Eigen::Vector3d c = f.centre_in_model;
    if (up) c -= c.dot(*up) * *up;
    centre.push_back(c);
    ref.push_back(track.At(f.stamp_ns));
  }
  const bool chords = !track.position_m.empty();

  // Windows (file comment, step 2).
  size_t start = 0, knot = 0;
  double model_sum = 0.0, ref_sum = 0.0;
  for (size_t i = 1; i < inside.size(); ++i) {
    if (ref[i].distance_m - ref[i - 1].distance_m > options.max_frame_gap_m) {
      if (ref[i - 1].distance_m > ref[start].distance_m) ++out.windows_broken;
      start = knot = i;
      model_sum = ref_sum = 0.0;
      continue;
    }
    const bool closes = ref[i].distance_m - ref[start].distance_m >= options.window_length_m;
    if (!closes && ref[i].distance_m - ref[knot].distance_m < options.knot_spacing_m) continue;
    model_sum += (centre[i] - centre[knot]).norm();
    ref_sum += chords ? (ref[i].position_m - ref[knot].position_m).norm() : ref[i].distance_m - ref[knot].distance_m;
    knot = i;
    if (!closes) continue;
    ScaleWindow w;
    w.start_ns = inside[start].stamp_ns;
    w.end_ns = inside[i].stamp_ns;
    w.frames = i - start + 1;
    w.model_distance = model_sum;
    w.reference_distance_m = ref_sum;
    w.metres_per_unit = model_sum > 0.0 ? ref_sum / model_sum : std::numeric_limits<double>::infinity();
    out.windows.push_back(w);
    start = i;
    model_sum = ref_sum = 0.0;
  }
  out.windows_total = out.windows.size();

  std::vector<double> ratios;
  for (const ScaleWindow& w : out.windows) {
    if (std::isfinite(w.metres_per_unit)) ratios.push_back(w.metres_per_unit);
  }
  if (ratios.size() < static_cast<size_t>(options.min_windows)) {
    const double travelled = ref.back().distance_m - ref.front().distance_m;
    Fail(error, std::to_string(ratios.size()) + " windows of " + Number(options.window_length_m) +
                    " m with camera motion (" + std::to_string(out.windows_total) + " complete, " +
                    std::to_string(out.windows_broken) + " broken at gaps over " +
                    Number(options.max_frame_gap_m) + " m; at least " + std::to_string(options.min_windows) +
                    " needed): the " + track.what + " travelled " + Number(travelled) + " m over the " +
                    std::to_string(inside.size()) + " frames in its time span");
    return std::nullopt;
  }

  // Robust gate around the median, then the inliers' total-distance ratio (file comment, step 3).
  const double median = core::Median(ratios);
  std::vector<double> deviations;
  for (double r : ratios) deviations.push_back(std::abs(r - median));
  const double robust_sigma = std::max(kMadToSigma * core::Median(deviations), kMinRelativeGate * median);
  double model_total = 0.0, ref_total = 0.0;
  for (ScaleWindow& w : out.windows) {
    w.inlier = std::isfinite(w.metres_per_unit) && std::abs(w.metres_per_unit - median) <= options.outlier_sigmas * robust_sigma;
    if (!w.inlier) continue;
    ++out.windows_used;
    model_total += w.model_distance;
    ref_total += w.reference_distance_m;
  }
  if (out.windows_used < 2) {  // cannot happen with min_windows >= 3 (half lie within one MAD)
    Fail(error, std::to_string(out.windows_used) + " of " + std::to_string(ratios.size()) +
                    " windows agree with the median ratio " + Number(median) + " m per unit");
    return std::nullopt;
  }
  const double s = ref_total / model_total;
  out.metres_per_unit = s;

  // Standard error (file comment, step 4).
  const size_t n = out.windows_used;
  double weighted_sq = 0.0, spread_sq = 0.0;
  std::vector<double> z(out.windows.size(), 0.0);
  for (size_t k = 0; k < out.windows.size(); ++k) {
    const ScaleWindow& w = out.windows[k];
    if (!w.inlier) continue;
    const double e = w.reference_distance_m - s * w.model_distance;
    weighted_sq += e * e / w.model_distance;
    spread_sq += (w.metres_per_unit - s) * (w.metres_per_unit - s);
    z[k] = e / std::sqrt(w.model_distance);
  }
  const double dof = static_cast<double>(n > 1 ? n - 1 : 1);
  double sigma = std::sqrt(weighted_sq / dof / model_total);
  double lag_sum = 0.0, sq_sum = 0.0;
  size_t pairs = 0;
  for (size_t k = 0; k < out.windows.size(); ++k) {
    if (!out.windows[k].inlier) continue;
    sq_sum += z[k] * z[k];
    if (k + 1 < out.windows.size() && out.windows[k + 1].inlier) {
      lag_sum += z[k] * z[k + 1];
      ++pairs;
    }
  }
  if (pairs >= 3 && sq_sum > 0.0) {
    out.residual_lag1_correlation = lag_sum / sq_sum;
    const double rho = std::clamp(out.residual_lag1_correlation, 0.0, kMaxLag1Correlation);
    sigma *= std::sqrt((1.0 + rho) / (1.0 - rho));
  }
  out.sigma = sigma;
  out.inlier_spread = std::sqrt(spread_sq / dof) / s;
  if (error) error->clear();
  return out;
}

void CheckOrThrow(const SessionScaleOptions& options) {
  std::string error;
  if (!options.Check(&error)) {
    throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) + ": " + error);
  }
}

}  // namespace

bool SessionScaleOptions::Check(std::string* error) const {
  if (!std::isfinite(window_length_m) || window_length_m <= 0.0) {
    return Fail(error, "SessionScaleOptions: window_length_m must be finite and > 0");
  }
  if (!std::isfinite(odometry_window_length_m) || odometry_window_length_m <= 0.0) {
    return Fail(error, "SessionScaleOptions: odometry_window_length_m must be finite and > 0");
  }
  if (!std::isfinite(knot_spacing_m) || knot_spacing_m <= 0.0 ||
      knot_spacing_m > std::min(window_length_m, odometry_window_length_m)) {
    return Fail(error, "SessionScaleOptions: knot_spacing_m must be in (0, both window lengths]");
  }
  if (!std::isfinite(max_frame_gap_m) || max_frame_gap_m <= 0.0) {
    return Fail(error, "SessionScaleOptions: max_frame_gap_m must be finite and > 0");
  }
  if (min_windows < 3) return Fail(error, "SessionScaleOptions: min_windows must be >= 3");
  if (std::isnan(outlier_sigmas) || outlier_sigmas <= 0.0) {
    return Fail(error, "SessionScaleOptions: outlier_sigmas must be > 0 (infinity: no rejection)");
  }
  if (up_in_model && (!up_in_model->allFinite() || up_in_model->norm() <= 0.0)) {
    return Fail(error, "SessionScaleOptions: up_in_model must be finite and non-zero");
  }
  if (error) error->clear();
  return true;
}

std::optional<SessionScale> FitScaleToOdometry(const std::vector<StampedCameraCentre>& cameras,
                                               const std::vector<core::OdometrySample>& odometry,
                                               const SessionScaleOptions& options, std::string* error) {
  CheckOrThrow(options);
  const std::optional<ReferenceTrack> track = TrackFromOdometry(odometry, error);
  if (!track) return std::nullopt;
  SessionScaleOptions odometry_options = options;
  odometry_options.window_length_m = options.odometry_window_length_m;
  return Fit(cameras, *track, odometry_options, error);
}

std::optional<SessionScale> FitScaleToSteps(const std::vector<StampedCameraCentre>& cameras,
                                            const std::vector<odometry::PdrStep>& steps,
                                            const SessionScaleOptions& options, std::string* error) {
  CheckOrThrow(options);
  const std::optional<ReferenceTrack> track = TrackFromSteps(steps, error);
  if (!track) return std::nullopt;
  return Fit(cameras, *track, options, error);
}

}  // namespace emloc::mapping
