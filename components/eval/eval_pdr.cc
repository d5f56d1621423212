// emloc_eval pdr: the documented PDR calibration command (issue 5).
//
//   emloc_eval pdr --floor DIR --json OUT [--max-paths N]
//
// DIR is an ILC floor folder (DIR/path_data_files/*.txt[.gz], or the path files
// directly in DIR). Fixed split: path files sorted by name, index % 4 == 3 are
// test paths, the rest map paths (with fewer than 4 paths the last one is the
// test path, reported as "split"). --max-paths keeps the first N files of the
// sorted list (their split indices unchanged).
//
// On the map paths: step detection, then alpha, b of l = alpha f + b by least
// squares over waypoint segments (CalibrateStepLength), then the heading offset
// map_from_north_rad as the 2D Procrustes rotation that best aligns the PDR
// segment displacements with the ground-truth ones (EstimateHeadingOffsetRad).
// On the test paths, with those parameters, per waypoint segment of at least
// kMinSegmentM: distance error |PDR - GT| / GT (PDR distance = sum of step
// lengths), its RMS in metres, and the direction error of the PDR displacement
// against the GT displacement. Ground truth is the straight line between
// consecutive waypoints (the ILC data has a few per path).

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>
#include <string>
#include <vector>

#include "components/eval/eval_cli.h"
#include "components/eval/eval_util.h"
#include "components/odometry/heading.h"
#include "components/odometry/motion.h"
#include "components/odometry/pdr.h"
#include "components/odometry/step_length.h"
#include "components/sensing/ilc_reader.h"

namespace emloc::eval {

namespace {

namespace fs = std::filesystem;
using odometry::PdrSegment;
using odometry::PdrStep;

constexpr double kMinSegmentM = 2.0;  // shorter segments: direction and ratio are noise

constexpr const char* kUsage =
    "usage: emloc_eval pdr --floor DIR --json OUT [--max-paths N]\n"
    "  Calibrates PDR (step length l = alpha*f + b, heading offset map_from_north) on the\n"
    "  floor's map paths and evaluates it on its test paths (sorted by name, index % 4 == 3).\n"
    "  --floor DIR      ILC floor folder (DIR/path_data_files/*.txt[.gz] or the files in DIR)\n"
    "  --json OUT       where to write the results (JSON)\n"
    "  --max-paths N    use only the first N path files of the sorted list\n";

int UsageError(std::ostream& err, const std::string& what) { return eval::UsageError(err, "pdr", what); }

struct PathRun {
  std::string name;
  bool test = false;
  std::vector<PdrStep> steps;
  std::vector<sensing::Waypoint> waypoints;
};

// Re-applies a step-length model and heading offset to steps detected once
// (step times, frequencies and world headings do not depend on them).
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

}  // namespace

int RunPdrEval(const EvalArgs& args, std::ostream& out, std::ostream& err) {
  fs::path floor_dir, json_path;
  long max_paths = -1;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&](std::string* v) { return NextValue(args, &i, v); };
    std::string v;
    if (a == "-h" || a == "--help") {
      out << kUsage;
      return 0;
    } else if (a == "--floor") {
      if (!value(&v)) return UsageError(err, "--floor needs a directory");
      floor_dir = v;
    } else if (a == "--json") {
      if (!value(&v)) return UsageError(err, "--json needs a file");
      json_path = v;
    } else if (a == "--max-paths") {
      if (!value(&v)) return UsageError(err, "--max-paths needs a number");
      char* end = nullptr;
      max_paths = std::strtol(v.c_str(), &end, 10);
      if (end == v.c_str() || *end != '\0' || max_paths < 1) {
        return UsageError(err, "--max-paths needs a positive integer, got '" + v + "'");
      }
    } else {
      return UsageError(err, "unknown option '" + a + "'");
    }
  }
  if (floor_dir.empty()) return UsageError(err, "--floor is required");
  if (json_path.empty()) return UsageError(err, "--json is required");

  std::error_code ec;
  fs::path files_dir = floor_dir / "path_data_files";
  if (!fs::is_directory(files_dir, ec)) files_dir = floor_dir;
  if (!fs::is_directory(files_dir, ec)) {
    err << "emloc_eval: error: pdr: not a directory: " << floor_dir.string() << "\n";
    return 1;
  }
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(files_dir, ec)) {
    const std::string name = entry.path().filename().string();
    auto ends_with = [&](const std::string& suffix) {
      return name.size() >= suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0;
    };
    if (entry.is_regular_file() && (ends_with(".txt") || ends_with(".txt.gz"))) files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end(),
            [](const fs::path& a, const fs::path& b) { return a.filename().string() < b.filename().string(); });
  if (max_paths > 0 && files.size() > static_cast<size_t>(max_paths)) files.resize(max_paths);
  if (files.size() < 2) {
    err << "emloc_eval: error: pdr: need at least 2 path files in " << files_dir.string() << ", found "
        << files.size() << "\n";
    return 1;
  }
  const bool fixed_split = files.size() >= 4;
  const std::string split = fixed_split ? "sorted by name, index % 4 == 3 test"
                                        : "last path test (fewer than 4 paths)";

  // Detection and world headings do not depend on alpha, b or the offset, so
  // each path is read and run once with the default model.
  const odometry::PdrOptions default_options;
  std::vector<PathRun> runs;
  size_t failed = 0;
  for (size_t i = 0; i < files.size(); ++i) {
    sensing::SensorTrace trace;
    std::string error;
    if (!sensing::ReadIlcPathFile(files[i], &trace, &error)) {
      err << "pdr: skipping " << files[i].filename().string() << ": " << error << "\n";
      ++failed;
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
    runs.push_back(std::move(run));
  }

  // 1. Step length on the map paths.
  std::vector<odometry::StepLengthSegment> calib_segments;
  size_t map_paths = 0, test_paths = 0, map_steps = 0, test_steps = 0;
  for (const PathRun& r : runs) {
    (r.test ? test_paths : map_paths)++;
    (r.test ? test_steps : map_steps) += r.steps.size();
    if (r.test) continue;
    for (const PdrSegment& s : odometry::SegmentsFromWaypoints(r.steps, r.waypoints)) {
      calib_segments.push_back({s.gt_displacement_m.norm(), s.step_frequencies_hz});
    }
  }
  if (map_paths == 0 || test_paths == 0) {
    err << "emloc_eval: error: pdr: need map and test paths (map " << map_paths << ", test " << test_paths << ")\n";
    return 1;
  }
  const auto calibration = odometry::CalibrateStepLength(calib_segments);
  if (!calibration) {
    err << "emloc_eval: error: pdr: step-length calibration failed (" << calib_segments.size()
        << " segments; too few usable)\n";
    return 1;
  }
  odometry::StepLengthModel model = default_options.step_length;
  model.alpha_m_per_hz = calibration->alpha_m_per_hz;
  model.b_m = calibration->b_m;
  err << "pdr: alpha " << model.alpha_m_per_hz << " m/Hz, b " << model.b_m << " m, calibration rms "
      << calibration->rms_error_m << " m over " << calibration->segments_used << " segments\n";

  // Baseline for the report: one constant step length (least squares over the
  // same segments), to show what the frequency term buys.
  double dn = 0.0, nn = 0.0;
  for (const auto& s : calib_segments) {
    if (s.distance_m < kMinSegmentM || s.step_frequencies_hz.empty()) continue;
    dn += s.distance_m * s.step_frequencies_hz.size();
    nn += static_cast<double>(s.step_frequencies_hz.size()) * s.step_frequencies_hz.size();
  }
  odometry::StepLengthModel constant_model = model;
  constant_model.alpha_m_per_hz = 0.0;
  constant_model.b_m = nn > 0.0 ? dn / nn : model.b_m;

  // 2. Heading offset on the map paths (floor-wide), and its spread per path.
  std::vector<Eigen::Vector2d> pdr_d, gt_d;
  std::vector<double> per_path_offsets;
  for (const PathRun& r : runs) {
    if (r.test) continue;
    std::vector<Eigen::Vector2d> p, g;
    for (const PdrSegment& s : odometry::SegmentsFromWaypoints(ApplyModel(r.steps, model, 0.0), r.waypoints)) {
      if (s.gt_displacement_m.norm() < kMinSegmentM || s.step_frequencies_hz.empty()) continue;
      p.push_back(s.pdr_displacement_m);
      g.push_back(s.gt_displacement_m);
    }
    if (const auto o = odometry::EstimateHeadingOffsetRad(p, g)) per_path_offsets.push_back(*o);
    pdr_d.insert(pdr_d.end(), p.begin(), p.end());
    gt_d.insert(gt_d.end(), g.begin(), g.end());
  }
  const double offset_rad = odometry::EstimateHeadingOffsetRad(pdr_d, gt_d).value_or(0.0);
  std::vector<double> offset_dev_deg;
  for (double o : per_path_offsets) {
    offset_dev_deg.push_back(std::abs(odometry::WrapAngleRad(o - offset_rad)) * 180.0 / M_PI);
  }
  err << "pdr: map_from_north " << offset_rad * 180.0 / M_PI << " deg (per-path deviation median "
      << Median(offset_dev_deg) << " deg)\n";

  // 3. Evaluation on the test paths.
  std::vector<double> dist_err_ratio, dist_err_m, heading_err_deg, freqs, path_err_ratio, constant_err_ratio;
  size_t test_segments = 0;
  for (const PathRun& r : runs) {
    if (!r.test) continue;
    const std::vector<PdrStep> steps = ApplyModel(r.steps, model, offset_rad);
    for (const PdrStep& s : steps) {
      if (!s.event.first_of_walk) freqs.push_back(s.event.frequency_hz);
    }
    double gt_total = 0.0, pdr_total = 0.0;
    for (const PdrSegment& s : odometry::SegmentsFromWaypoints(steps, r.waypoints)) {
      const double gt = s.gt_displacement_m.norm();
      gt_total += gt;
      pdr_total += s.pdr_distance_m;
      if (gt < kMinSegmentM) continue;
      ++test_segments;
      dist_err_ratio.push_back(std::abs(s.pdr_distance_m - gt) / gt);
      constant_err_ratio.push_back(std::abs(constant_model.b_m * s.step_frequencies_hz.size() - gt) / gt);
      dist_err_m.push_back(s.pdr_distance_m - gt);
      if (s.pdr_displacement_m.norm() > 1e-6) {
        const double e = odometry::WrapAngleRad(std::atan2(s.pdr_displacement_m.y(), s.pdr_displacement_m.x()) -
                                                std::atan2(s.gt_displacement_m.y(), s.gt_displacement_m.x()));
        heading_err_deg.push_back(std::abs(e) * 180.0 / M_PI);
      }
    }
    if (gt_total >= kMinSegmentM) path_err_ratio.push_back(std::abs(pdr_total - gt_total) / gt_total);
  }
  double sq = 0.0;
  for (double e : dist_err_m) sq += e * e;
  const double rms_m = dist_err_m.empty() ? std::nan("") : std::sqrt(sq / dist_err_m.size());

  std::ostringstream json;
  json << "{\n"
       << "  \"data\": \"real (ILC)\",\n"
       << "  \"floor\": " << JsonString(floor_dir.string()) << ",\n"
       << "  \"split\": " << JsonString(split) << ",\n"
       << "  \"paths\": " << runs.size() << ",\n"
       << "  \"map_paths\": " << map_paths << ",\n"
       << "  \"test_paths\": " << test_paths << ",\n"
       << "  \"failed_paths\": " << failed << ",\n"
       << "  \"steps\": " << test_steps << ",\n"
       << "  \"map_steps\": " << map_steps << ",\n"
       << "  \"alpha\": " << JsonNumber(model.alpha_m_per_hz) << ",\n"
       << "  \"b\": " << JsonNumber(model.b_m) << ",\n"
       << "  \"calibration_rms_m\": " << JsonNumber(calibration->rms_error_m) << ",\n"
       << "  \"calibration_segments\": " << calibration->segments_used << ",\n"
       << "  \"map_from_north_deg\": " << JsonNumber(offset_rad * 180.0 / M_PI) << ",\n"
       << "  \"heading_offset_path_deviation_deg_median\": " << JsonNumber(Median(offset_dev_deg)) << ",\n"
       << "  \"test_segments\": " << test_segments << ",\n"
       << "  \"step_length_rms_m\": " << JsonNumber(rms_m) << ",\n"
       << "  \"distance_error_pct\": " << JsonNumber(100.0 * Median(dist_err_ratio)) << ",\n"
       << "  \"constant_step_m\": " << JsonNumber(constant_model.b_m) << ",\n"
       << "  \"constant_step_distance_error_pct\": " << JsonNumber(100.0 * Median(constant_err_ratio)) << ",\n"
       << "  \"path_distance_error_pct_median\": " << JsonNumber(100.0 * Median(path_err_ratio)) << ",\n"
       << "  \"step_frequency_hz_median\": " << JsonNumber(Median(freqs)) << ",\n"
       << "  \"heading_error_deg_median\": " << JsonNumber(Median(heading_err_deg)) << "\n"
       << "}\n";

  std::string write_error;
  if (!WriteFileAtomically(json_path, json.str(), &write_error)) {
    err << "emloc_eval: error: pdr: " << write_error << "\n";
    return 1;
  }
  err << "pdr: wrote " << json_path.string() << "\n";
  out << json.str();
  return 0;
}

}  // namespace emloc::eval
