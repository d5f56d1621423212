#include "emloc/sidechannel/floor_protocol.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace emloc::sidechannel {

namespace fs = std::filesystem;

bool FloorProtocolOptions::Check(std::string* error) const {
  if (test_modulo < 1) {
    *error = "test_modulo must be >= 1";
    return false;
  }
  if (test_remainder < 0 || test_remainder >= test_modulo) {
    *error = "test_remainder must be in [0, test_modulo)";
    return false;
  }
  if (!(coverage_radius_m > 0.0) || !std::isfinite(coverage_radius_m)) {
    *error = "coverage_radius_m must be positive and finite";
    return false;
  }
  return true;
}

namespace {

bool IsPathFileName(const std::string& name) {
  auto ends_with = [&](const std::string& suffix) {
    return name.size() >= suffix.size() &&
           name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0;
  };
  return ends_with(".txt") || ends_with(".txt.gz");
}

void CheckSorted(const std::vector<core::Waypoint>& waypoints) {
  for (size_t i = 1; i < waypoints.size(); ++i) {
    if (waypoints[i].stamp_ns < waypoints[i - 1].stamp_ns) {
      throw std::invalid_argument("waypoints are not sorted by stamp");
    }
  }
}

// Index i such that waypoints[i].stamp <= t <= waypoints[i+1].stamp; nullopt outside.
std::optional<size_t> Bracket(const std::vector<core::Waypoint>& waypoints, int64_t t) {
  if (waypoints.empty() || t < waypoints.front().stamp_ns || t > waypoints.back().stamp_ns) {
    return std::nullopt;
  }
  auto it = std::upper_bound(waypoints.begin(), waypoints.end(), t,
                             [](int64_t s, const core::Waypoint& w) { return s < w.stamp_ns; });
  size_t i = static_cast<size_t>(it - waypoints.begin());
  // t >= front, so i >= 1; clamp to the last segment when t == back.
  i = std::min(i, waypoints.size() - 1);
  return i == 0 ? 0 : i - 1;
}

double Fraction(const core::Waypoint& a, const core::Waypoint& b, int64_t t) {
  if (b.stamp_ns == a.stamp_ns) return 0.0;
  return static_cast<double>(t - a.stamp_ns) / static_cast<double>(b.stamp_ns - a.stamp_ns);
}

}  // namespace

std::optional<std::vector<fs::path>> ListPathFiles(const fs::path& floor_dir, std::string* error) {
  fs::path dir = floor_dir / "path_data_files";
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) dir = floor_dir;
  if (!fs::is_directory(dir, ec)) {
    *error = "not a floor folder: " + floor_dir.string();
    return std::nullopt;
  }
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    if (entry.is_regular_file() && IsPathFileName(entry.path().filename().string())) {
      files.push_back(entry.path());
    }
  }
  if (ec) {
    *error = "cannot list " + dir.string() + ": " + ec.message();
    return std::nullopt;
  }
  if (files.empty()) {
    *error = "no path files (*.txt, *.txt.gz) in " + dir.string();
    return std::nullopt;
  }
  std::sort(files.begin(), files.end(),
            [](const fs::path& a, const fs::path& b) { return a.filename() < b.filename(); });
  return files;
}

std::optional<FloorSplit> SplitFloor(const fs::path& floor_dir, const FloorProtocolOptions& options,
                                     std::string* error) {
  std::string why;
  if (!options.Check(&why)) throw std::invalid_argument("FloorProtocolOptions: " + why);
  const std::optional<std::vector<fs::path>> listed = ListPathFiles(floor_dir, error);
  if (!listed) return std::nullopt;
  const std::vector<fs::path>& files = *listed;
  FloorSplit split;
  for (size_t i = 0; i < files.size(); ++i) {
    const bool test = static_cast<int>(i % static_cast<size_t>(options.test_modulo)) ==
                      options.test_remainder;
    (test ? split.test_paths : split.map_paths).push_back(files[i]);
  }
  return split;
}

std::optional<Eigen::Vector2d> InterpolateGroundTruth(
    const std::vector<core::Waypoint>& waypoints, int64_t stamp_ns) {
  CheckSorted(waypoints);
  const auto i = Bracket(waypoints, stamp_ns);
  if (!i) return std::nullopt;
  if (*i + 1 >= waypoints.size()) return waypoints[*i].position_m;
  const auto& a = waypoints[*i];
  const auto& b = waypoints[*i + 1];
  const double f = Fraction(a, b, stamp_ns);
  return Eigen::Vector2d(a.position_m + f * (b.position_m - a.position_m));
}

std::optional<double> WalkedDistanceAt(const std::vector<core::Waypoint>& waypoints,
                                       int64_t stamp_ns) {
  CheckSorted(waypoints);
  const auto i = Bracket(waypoints, stamp_ns);
  if (!i) return std::nullopt;
  double walked = 0.0;
  for (size_t k = 0; k < *i; ++k) {
    walked += (waypoints[k + 1].position_m - waypoints[k].position_m).norm();
  }
  if (*i + 1 < waypoints.size()) {
    const auto& a = waypoints[*i];
    const auto& b = waypoints[*i + 1];
    walked += Fraction(a, b, stamp_ns) * (b.position_m - a.position_m).norm();
  }
  return walked;
}

Coverage::Coverage(const std::vector<std::vector<core::Waypoint>>& walks, double radius_m)
    : radius_m_(radius_m) {
  if (!(radius_m > 0.0)) throw std::invalid_argument("Coverage: radius_m must be positive");
  for (const auto& walk : walks) {
    if (walk.size() == 1) segments_.push_back({walk[0].position_m, walk[0].position_m});
    for (size_t i = 1; i < walk.size(); ++i) {
      segments_.push_back({walk[i - 1].position_m, walk[i].position_m});
    }
  }
}

double Coverage::DistanceToMap(const Eigen::Vector2d& p) const {
  double best = std::numeric_limits<double>::infinity();
  for (const Segment& s : segments_) {
    const Eigen::Vector2d ab = s.b - s.a;
    const double len2 = ab.squaredNorm();
    const double t = len2 > 0.0 ? std::clamp((p - s.a).dot(ab) / len2, 0.0, 1.0) : 0.0;
    best = std::min(best, (s.a + t * ab - p).norm());
  }
  return best;
}

}  // namespace emloc::sidechannel
