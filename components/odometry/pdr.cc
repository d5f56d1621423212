#include "emloc/odometry/pdr.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace emloc::odometry {

bool PdrOptions::Check(std::string* error) const {
  if (!step.Check(error) || !heading.Check(error) || !step_length.Check(error)) return false;
  auto nonneg = [](double v) { return std::isfinite(v) && v >= 0.0; };
  if (!std::isfinite(map_from_north_rad) || !nonneg(step_length_sigma_m) ||
      !nonneg(heading_change_sigma_rad) || !nonneg(heading_sigma_rad)) {
    if (error) *error = "PdrOptions: map_from_north_rad finite, sigmas finite and >= 0";
    return false;
  }
  if (error) error->clear();
  return true;
}

Pdr::Pdr(const PdrOptions& options)
    : options_(options), detector_(options.step), heading_(options.heading) {
  std::string error;
  if (!options_.Check(&error)) {
    throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) + ": " + error);
  }
}

void Pdr::AddMagnetic(const core::MagneticSample& sample) { heading_.AddMagnetic(sample); }

std::optional<PdrStep> Pdr::AddImu(const core::ImuSample& sample) {
  heading_.AddImu(sample);
  if (const auto h = heading_.heading_world_rad()) {
    sum_cos_ += std::cos(*h);
    sum_sin_ += std::sin(*h);
  }
  const std::optional<StepEvent> event = detector_.Add(sample);
  if (!event) return std::nullopt;

  std::optional<double> heading_world;
  if (std::hypot(sum_cos_, sum_sin_) > 1e-9) {
    heading_world = std::atan2(sum_sin_, sum_cos_);
  } else {
    heading_world = heading_.heading_world_rad();
  }
  sum_cos_ = sum_sin_ = 0.0;
  if (!heading_world) {
    ++dropped_steps_;
    return std::nullopt;
  }

  PdrStep step;
  step.event = *event;
  step.length_m = options_.step_length.LengthM(event->frequency_hz);
  step.heading_map_rad = WrapAngleRad(*heading_world + options_.map_from_north_rad);
  step.displacement_map_m =
      step.length_m * Eigen::Vector2d(std::cos(step.heading_map_rad), std::sin(step.heading_map_rad));

  // The body frame of a walker is its previous walking direction; the first
  // step of a trace has none, so it turns by zero.
  step.increment = IncrementFromStep(event->stamp_ns, event->prev_stamp_ns, step.length_m, step.heading_map_rad,
                                     prev_heading_map_rad_, options_);
  prev_heading_map_rad_ = step.heading_map_rad;
  return step;
}

MotionIncrement IncrementFromStep(int64_t stamp_ns, int64_t prev_stamp_ns, double length_m, double heading_map_rad,
                                  std::optional<double> prev_heading_map_rad, const PdrOptions& options) {
  const double delta = prev_heading_map_rad ? WrapAngleRad(heading_map_rad - *prev_heading_map_rad) : 0.0;
  MotionIncrement inc;
  inc.stamp_ns = stamp_ns;
  inc.prev_stamp_ns = prev_stamp_ns;
  inc.source = MotionSource::kPdr;
  inc.delta_position_m = length_m * Eigen::Vector2d(std::cos(delta), std::sin(delta));
  inc.delta_heading_rad = delta;
  Eigen::Matrix<double, 3, 2> j;
  j << std::cos(delta), -length_m * std::sin(delta),  //
      std::sin(delta), length_m * std::cos(delta),    //
      0.0, 1.0;
  const Eigen::Vector2d var(options.step_length_sigma_m * options.step_length_sigma_m,
                            options.heading_change_sigma_rad * options.heading_change_sigma_rad);
  inc.covariance = j * var.asDiagonal() * j.transpose();
  inc.covariance += Eigen::Matrix3d::Identity() * 1e-9;  // keeps it invertible for a zero-sigma config
  inc.heading_map_rad = heading_map_rad;
  inc.heading_variance_rad2 = options.heading_sigma_rad * options.heading_sigma_rad;
  return inc;
}

PdrCalibration CalibratePdr(const std::vector<core::SensorTrace>& walks, const PdrOptions& base,
                            double min_segment_m) {
  PdrCalibration out;
  out.options = base;
  PdrOptions& pdr = out.options;
  std::vector<std::vector<PdrStep>> runs;
  std::vector<StepLengthSegment> segments;
  for (const auto& t : walks) {
    runs.push_back(RunPdr(t, pdr));
    for (const auto& s : SegmentsFromWaypoints(runs.back(), t.waypoints)) {
      segments.push_back({s.gt_displacement_m.norm(), s.step_frequencies_hz});
    }
  }
  if (const auto c = CalibrateStepLength(segments)) {
    pdr.step_length.alpha_m_per_hz = c->alpha_m_per_hz;
    pdr.step_length.b_m = c->b_m;
    out.step_length_calibrated = true;
  }
  std::vector<Eigen::Vector2d> pdr_d, gt_d;
  for (size_t i = 0; i < runs.size(); ++i) {
    std::vector<PdrStep> steps = runs[i];
    for (auto& s : steps) {
      s.length_m = pdr.step_length.LengthM(s.event.frequency_hz);
      s.displacement_map_m = s.length_m * Eigen::Vector2d(std::cos(s.heading_map_rad), std::sin(s.heading_map_rad));
    }
    for (const auto& s : SegmentsFromWaypoints(steps, walks[i].waypoints)) {
      if (s.gt_displacement_m.norm() < min_segment_m || s.step_frequencies_hz.empty()) continue;
      pdr_d.push_back(s.pdr_displacement_m);
      gt_d.push_back(s.gt_displacement_m);
    }
  }
  out.heading_segments = pdr_d.size();
  pdr.map_from_north_rad = EstimateHeadingOffsetRad(pdr_d, gt_d).value_or(0.0);
  return out;
}

std::vector<PdrStep> RunPdr(const core::SensorTrace& trace, const PdrOptions& options) {
  Pdr pdr(options);
  std::vector<PdrStep> steps;
  size_t m = 0;
  for (const core::ImuSample& s : trace.imu) {
    // Magnetometer samples up to (and at) this IMU stamp first.
    while (m < trace.magnetic.size() && trace.magnetic[m].stamp_ns <= s.stamp_ns) {
      pdr.AddMagnetic(trace.magnetic[m++]);
    }
    if (auto step = pdr.AddImu(s)) steps.push_back(*step);
  }
  return steps;
}

std::vector<PdrSegment> SegmentsFromWaypoints(const std::vector<PdrStep>& steps,
                                              const std::vector<core::Waypoint>& waypoints) {
  std::vector<PdrSegment> segments;
  size_t k = 0;
  for (size_t w = 0; w + 1 < waypoints.size(); ++w) {
    PdrSegment seg;
    seg.start_ns = waypoints[w].stamp_ns;
    seg.end_ns = waypoints[w + 1].stamp_ns;
    if (seg.end_ns <= seg.start_ns) continue;
    seg.gt_displacement_m = waypoints[w + 1].position_m - waypoints[w].position_m;
    while (k < steps.size() && steps[k].event.stamp_ns < seg.start_ns) ++k;
    for (size_t i = k; i < steps.size() && steps[i].event.stamp_ns < seg.end_ns; ++i) {
      seg.pdr_displacement_m += steps[i].displacement_map_m;
      seg.pdr_distance_m += steps[i].length_m;
      seg.step_frequencies_hz.push_back(steps[i].event.frequency_hz);
    }
    segments.push_back(std::move(seg));
  }
  return segments;
}

}  // namespace emloc::odometry
