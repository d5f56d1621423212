// emloc_eval pdr: see eval_pdr.h.

#include "tools/eval/eval_pdr.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "emloc/core/statistics.h"
#include "emloc/odometry/heading.h"
#include "emloc/odometry/motion.h"
#include "emloc/odometry/pdr.h"
#include "emloc/odometry/step_length.h"
#include "emloc/sensing/ilc_reader.h"
#include "emloc/sidechannel/floor_protocol.h"
#include "tools/common/cli.h"
#include "tools/common/json.h"
#include "tools/eval/eval_floor.h"

namespace emloc::eval {

namespace {

namespace fs = std::filesystem;
using core::Median;
using odometry::PdrSegment;
using odometry::PdrStep;
using tools::Json;
using tools::Real;

constexpr double kMinSegmentM = 2.0;  // shorter segments: direction and ratio are noise

struct PathRun {
  std::string name;
  bool test = false;
  std::vector<PdrStep> steps;
  std::vector<core::Waypoint> waypoints;
};

// Every path read and run once with the default PDR model: detection and world headings do not
// depend on alpha, b or the heading offset.
struct FloorRuns {
  std::string split;  // how test paths were chosen
  std::vector<PathRun> runs;
  size_t failed = 0;  // path files that could not be read
};

// Re-applies a step-length model and heading offset to steps detected once.
std::vector<PdrStep> ApplyModel(const std::vector<PdrStep>& steps, const odometry::StepLengthModel& model,
                                double extra_heading_rad) {
  std::vector<PdrStep> out = steps;
  for (PdrStep& s : out) {
    s.length_m = model.LengthM(s.event.frequency_hz);
    s.heading_map_rad = odometry::WrapAngleRad(s.heading_map_rad + extra_heading_rad);
    s.displacement_map_m = s.length_m * Eigen::Vector2d(std::cos(s.heading_map_rad), std::sin(s.heading_map_rad));
  }
  return out;
}

FloorRuns DetectSteps(const PdrEvalOptions& options, std::ostream& err) {
  std::string error;
  std::optional<std::vector<fs::path>> listed = sidechannel::ListPathFiles(options.floor, &error);
  if (!listed) throw std::runtime_error(error);
  std::vector<fs::path>& files = *listed;
  if (options.max_paths > 0 && files.size() > static_cast<size_t>(options.max_paths)) {
    files.resize(options.max_paths);
  }
  if (files.size() < 2) {
    throw std::runtime_error("need at least 2 path files in " + options.floor.string() + ", found " +
                             std::to_string(files.size()));
  }
  const bool fixed_split = files.size() >= 4;
  FloorRuns floor;
  floor.split = fixed_split ? "sorted by name, index % 4 == 3 test" : "last path test (fewer than 4 paths)";
  const odometry::PdrOptions default_options;
  for (size_t i = 0; i < files.size(); ++i) {
    core::SensorTrace trace;
    if (!sensing::ReadIlcPathFile(files[i], &trace, &error)) {
      err << "pdr: skipping " << files[i].filename().string() << ": " << error << "\n";
      ++floor.failed;
      continue;
    }
    PathRun run;
    run.name = files[i].filename().string();
    run.test = fixed_split ? (i % 4 == 3) : (i + 1 == files.size());
    run.steps = odometry::RunPdr(trace, default_options);
    run.waypoints = trace.waypoints;
    err << "pdr: [" << (i + 1) << "/" << files.size() << "] " << run.name << (run.test ? " (test)" : " (map)")
        << ": " << trace.imu.size() << " imu, " << run.steps.size() << " steps, " << run.waypoints.size()
        << " waypoints\n";
    floor.runs.push_back(std::move(run));
  }
  return floor;
}

// The calibrated model and what the report says of it.
struct Calibration {
  odometry::StepLengthModel model;           // alpha, b from the map paths
  odometry::StepLengthModel constant_model;  // one constant step length (the baseline)
  double rms_error_m = 0.0;
  size_t segments_used = 0;
  double offset_rad = 0.0;                    // heading offset map_from_north
  std::vector<double> offset_deviation_deg;   // per map path, from the floor-wide offset
};

Calibration Calibrate(const std::vector<PathRun>& runs, std::ostream& err) {
  // 1. Step length on the map paths.
  std::vector<odometry::StepLengthSegment> segments;
  for (const PathRun& r : runs) {
    if (r.test) continue;
    for (const PdrSegment& s : odometry::SegmentsFromWaypoints(r.steps, r.waypoints)) {
      segments.push_back({s.gt_displacement_m.norm(), s.step_frequencies_hz});
    }
  }
  const auto fit = odometry::CalibrateStepLength(segments);
  if (!fit) {
    throw std::runtime_error("step-length calibration failed (" + std::to_string(segments.size()) +
                             " segments; too few usable)");
  }
  Calibration c;
  c.model = odometry::PdrOptions{}.step_length;
  c.model.alpha_m_per_hz = fit->alpha_m_per_hz;
  c.model.b_m = fit->b_m;
  c.rms_error_m = fit->rms_error_m;
  c.segments_used = fit->segments_used;
  err << "pdr: alpha " << c.model.alpha_m_per_hz << " m/Hz, b " << c.model.b_m << " m, calibration rms "
      << c.rms_error_m << " m over " << c.segments_used << " segments\n";

  // The baseline for the report: one constant step length (least squares over the same
  // segments), to show what the frequency term buys.
  double dn = 0.0, nn = 0.0;
  for (const auto& s : segments) {
    if (s.distance_m < kMinSegmentM || s.step_frequencies_hz.empty()) continue;
    dn += s.distance_m * s.step_frequencies_hz.size();
    nn += static_cast<double>(s.step_frequencies_hz.size()) * s.step_frequencies_hz.size();
  }
  c.constant_model = c.model;
  c.constant_model.alpha_m_per_hz = 0.0;
  c.constant_model.b_m = nn > 0.0 ? dn / nn : c.model.b_m;

  // 2. Heading offset on the map paths (floor-wide), and its spread per path.
  std::vector<Eigen::Vector2d> pdr_d, gt_d;
  std::vector<double> per_path_offsets;
  for (const PathRun& r : runs) {
    if (r.test) continue;
    std::vector<Eigen::Vector2d> p, g;
    for (const PdrSegment& s : odometry::SegmentsFromWaypoints(ApplyModel(r.steps, c.model, 0.0), r.waypoints)) {
      if (s.gt_displacement_m.norm() < kMinSegmentM || s.step_frequencies_hz.empty()) continue;
      p.push_back(s.pdr_displacement_m);
      g.push_back(s.gt_displacement_m);
    }
    if (const auto o = odometry::EstimateHeadingOffsetRad(p, g)) per_path_offsets.push_back(*o);
    pdr_d.insert(pdr_d.end(), p.begin(), p.end());
    gt_d.insert(gt_d.end(), g.begin(), g.end());
  }
  c.offset_rad = odometry::EstimateHeadingOffsetRad(pdr_d, gt_d).value_or(0.0);
  for (double o : per_path_offsets) {
    c.offset_deviation_deg.push_back(std::abs(odometry::WrapAngleRad(o - c.offset_rad)) * 180.0 / M_PI);
  }
  err << "pdr: map_from_north " << c.offset_rad * 180.0 / M_PI << " deg (per-path deviation median "
      << Median(c.offset_deviation_deg) << " deg)\n";
  return c;
}

// Per-segment and per-path errors on the test paths.
struct TestScores {
  size_t segments = 0;
  std::vector<double> distance_error_ratio, distance_error_m, heading_error_deg, frequencies_hz,
      path_error_ratio, constant_error_ratio;
};

TestScores ScoreTestPaths(const std::vector<PathRun>& runs, const Calibration& c) {
  TestScores t;
  for (const PathRun& r : runs) {
    if (!r.test) continue;
    const std::vector<PdrStep> steps = ApplyModel(r.steps, c.model, c.offset_rad);
    for (const PdrStep& s : steps) {
      if (!s.event.first_of_walk) t.frequencies_hz.push_back(s.event.frequency_hz);
    }
    double gt_total = 0.0, pdr_total = 0.0;
    for (const PdrSegment& s : odometry::SegmentsFromWaypoints(steps, r.waypoints)) {
      const double gt = s.gt_displacement_m.norm();
      gt_total += gt;
      pdr_total += s.pdr_distance_m;
      if (gt < kMinSegmentM) continue;
      ++t.segments;
      t.distance_error_ratio.push_back(std::abs(s.pdr_distance_m - gt) / gt);
      t.constant_error_ratio.push_back(std::abs(c.constant_model.b_m * s.step_frequencies_hz.size() - gt) / gt);
      t.distance_error_m.push_back(s.pdr_distance_m - gt);
      if (s.pdr_displacement_m.norm() > 1e-6) {
        const double e = odometry::WrapAngleRad(std::atan2(s.pdr_displacement_m.y(), s.pdr_displacement_m.x()) -
                                                std::atan2(s.gt_displacement_m.y(), s.gt_displacement_m.x()));
        t.heading_error_deg.push_back(std::abs(e) * 180.0 / M_PI);
      }
    }
    if (gt_total >= kMinSegmentM) t.path_error_ratio.push_back(std::abs(pdr_total - gt_total) / gt_total);
  }
  return t;
}

Json Report(const PdrEvalOptions& options, const FloorRuns& floor, const Calibration& c, const TestScores& t) {
  size_t map_paths = 0, test_paths = 0, map_steps = 0, test_steps = 0;
  for (const PathRun& r : floor.runs) {
    (r.test ? test_paths : map_paths)++;
    (r.test ? test_steps : map_steps) += r.steps.size();
  }
  double sq = 0.0;
  for (double e : t.distance_error_m) sq += e * e;
  const double rms_m = t.distance_error_m.empty() ? std::nan("") : std::sqrt(sq / t.distance_error_m.size());
  Json j;
  j["data"] = "real (ILC)";
  j["floor"] = options.floor.string();
  j["split"] = floor.split;
  j["paths"] = floor.runs.size();
  j["map_paths"] = map_paths;
  j["test_paths"] = test_paths;
  j["failed_paths"] = floor.failed;
  j["steps"] = test_steps;
  j["map_steps"] = map_steps;
  j["alpha"] = Real(c.model.alpha_m_per_hz);
  j["b"] = Real(c.model.b_m);
  j["calibration_rms_m"] = Real(c.rms_error_m);
  j["calibration_segments"] = c.segments_used;
  j["map_from_north_deg"] = Real(c.offset_rad * 180.0 / M_PI);
  j["heading_offset_path_deviation_deg_median"] = Real(Median(c.offset_deviation_deg));
  j["test_segments"] = t.segments;
  j["step_length_rms_m"] = Real(rms_m);
  j["distance_error_pct"] = Real(100.0 * Median(t.distance_error_ratio));
  j["constant_step_m"] = Real(c.constant_model.b_m);
  j["constant_step_distance_error_pct"] = Real(100.0 * Median(t.constant_error_ratio));
  j["path_distance_error_pct_median"] = Real(100.0 * Median(t.path_error_ratio));
  j["step_frequency_hz_median"] = Real(Median(t.frequencies_hz));
  j["heading_error_deg_median"] = Real(Median(t.heading_error_deg));
  return j;
}

}  // namespace

bool PdrEvalOptions::Check(std::string* error) const {
  if (max_paths < 0) {
    *error = "--max-paths must be >= 1";
    return false;
  }
  return true;
}

void BindPdrEvalOptions(CLI::App& app, PdrEvalOptions& o) {
  BindFloorAndJson(app, &o.floor, &o.json);
  app.add_option("--max-paths", o.max_paths, "use only the first N path files of the sorted list")
      ->check(tools::kPositive)
      ->type_name("N");
  app.footer(
      "Calibrates PDR (step length l = alpha*f + b, heading offset map_from_north) on the floor's map "
      "paths and evaluates it on its test paths (sorted by name, index % 4 == 3).");
}

int RunPdrEval(const PdrEvalOptions& options, std::ostream& out, std::ostream& err) {
  const FloorRuns floor = DetectSteps(options, err);
  size_t map_paths = 0, test_paths = 0;
  for (const PathRun& r : floor.runs) (r.test ? test_paths : map_paths)++;
  if (map_paths == 0 || test_paths == 0) {
    throw std::runtime_error("need map and test paths (map " + std::to_string(map_paths) + ", test " +
                             std::to_string(test_paths) + ")");
  }
  const Calibration calibration = Calibrate(floor.runs, err);
  const TestScores scores = ScoreTestPaths(floor.runs, calibration);
  const Json report = Report(options, floor, calibration, scores);
  std::string error;
  if (!tools::WriteJsonFile(options.json, report, &error)) throw std::runtime_error(error);
  err << "pdr: wrote " << options.json.string() << "\n";
  out << tools::Dump(report);
  return 0;
}

}  // namespace emloc::eval
