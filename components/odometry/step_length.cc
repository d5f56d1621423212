#include "emloc/odometry/step_length.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/Dense>

namespace emloc::odometry {

StepLengthModel IlcSite1F3StepLength() {
  StepLengthModel model;
  model.alpha_m_per_hz = -0.224;
  model.b_m = 1.131;
  return model;
}

double StepLengthModel::LengthM(double frequency_hz) const {
  if (!std::isfinite(frequency_hz)) return min_length_m;
  return std::clamp(alpha_m_per_hz * frequency_hz + b_m, min_length_m, max_length_m);
}

bool StepLengthModel::Check(std::string* error) const {
  if (!std::isfinite(alpha_m_per_hz) || !std::isfinite(b_m) || !std::isfinite(min_length_m) ||
      !std::isfinite(max_length_m) || min_length_m < 0.0 || max_length_m < min_length_m) {
    if (error) *error = "StepLengthModel: alpha, b must be finite and 0 <= min_length_m <= max_length_m";
    return false;
  }
  if (error) error->clear();
  return true;
}

bool StepLengthCalibrationOptions::Check(std::string* error) const {
  if (!std::isfinite(min_distance_m) || min_distance_m < 0.0 || !std::isfinite(outlier_factor) ||
      max_iterations < 1) {
    if (error) *error = "StepLengthCalibrationOptions: min_distance_m >= 0, finite outlier_factor, max_iterations >= 1";
    return false;
  }
  if (error) error->clear();
  return true;
}

double PredictedDistanceM(const StepLengthModel& model, const StepLengthSegment& segment) {
  double d = 0.0;
  for (double f : segment.step_frequencies_hz) d += model.LengthM(f);
  return d;
}

std::optional<StepLengthCalibration> CalibrateStepLength(const std::vector<StepLengthSegment>& segments,
                                                         const StepLengthCalibrationOptions& options) {
  std::string error;
  if (!options.Check(&error)) {
    throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) + ": " + error);
  }
  struct Row {
    double f_sum, n, d;
  };
  std::vector<Row> rows;
  for (const StepLengthSegment& s : segments) {
    if (!std::isfinite(s.distance_m) || s.distance_m < options.min_distance_m) continue;
    if (s.step_frequencies_hz.size() < options.min_steps) continue;
    double f_sum = 0.0;
    bool finite = true;
    for (double f : s.step_frequencies_hz) {
      finite = finite && std::isfinite(f);
      f_sum += f;
    }
    if (!finite) continue;
    rows.push_back({f_sum, static_cast<double>(s.step_frequencies_hz.size()), s.distance_m});
  }

  std::vector<bool> keep(rows.size(), true);
  std::optional<StepLengthCalibration> result;
  for (int iteration = 0; iteration < options.max_iterations; ++iteration) {
    Eigen::Matrix2d ata = Eigen::Matrix2d::Zero();
    Eigen::Vector2d atb = Eigen::Vector2d::Zero();
    size_t used = 0;
    for (size_t i = 0; i < rows.size(); ++i) {
      if (!keep[i]) continue;
      const Eigen::Vector2d a(rows[i].f_sum, rows[i].n);
      ata += a * a.transpose();
      atb += a * rows[i].d;
      ++used;
    }
    if (used < 2) return result;
    // Relative conditioning: identical mean frequencies make ata singular.
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(ata);
    if (es.eigenvalues()(0) <= 1e-10 * es.eigenvalues()(1)) return result;
    const Eigen::Vector2d x = ata.ldlt().solve(atb);
    std::vector<double> residuals(rows.size(), 0.0);
    double sq = 0.0;
    for (size_t i = 0; i < rows.size(); ++i) {
      residuals[i] = x(0) * rows[i].f_sum + x(1) * rows[i].n - rows[i].d;
      if (keep[i]) sq += residuals[i] * residuals[i];
    }
    StepLengthCalibration c;
    c.alpha_m_per_hz = x(0);
    c.b_m = x(1);
    c.rms_error_m = std::sqrt(sq / used);
    c.segments_used = used;
    c.segments_rejected = rows.size() - used;
    result = c;
    if (options.outlier_factor <= 0.0) break;
    bool changed = false;
    for (size_t i = 0; i < rows.size(); ++i) {
      const bool k = std::abs(residuals[i]) <= options.outlier_factor * c.rms_error_m;
      if (keep[i] && !k) {
        keep[i] = false;
        changed = true;
      }
    }
    if (!changed) break;
  }
  return result;
}

}  // namespace emloc::odometry
