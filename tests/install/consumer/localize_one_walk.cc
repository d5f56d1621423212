// Localises the start of a real ILC walk with the installed EM-LOC libraries only: the radio map
// of the floor's mapping walks, PDR on the walk's IMU, the particle filter on steps and WiFi scans
// (emloc::localizer's DeviceLocalizer, the loop the localizer component runs). Prints one line per
// WiFi scan and the error against the walk's surveyed waypoints.
//
//   localize_one_walk <floor mapping dir> <walk.txt[.gz]> [seconds]
//
// Exit 0 when the filter started, every published pose is finite and the last error is known.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include <emloc/core/sensor_trace.h>
#include <emloc/localizer/device_localizer.h>
#include <emloc/odometry/pdr.h>
#include <emloc/sensing/ilc_reader.h>

namespace {

// The surveyed position at `stamp_ns`, linear between the two waypoints around it.
bool TruthAt(const emloc::core::SensorTrace& trace, int64_t stamp_ns, Eigen::Vector2d* out) {
  const auto& w = trace.waypoints;
  for (size_t i = 1; i < w.size(); ++i) {
    if (w[i - 1].stamp_ns <= stamp_ns && stamp_ns <= w[i].stamp_ns) {
      const double span = static_cast<double>(w[i].stamp_ns - w[i - 1].stamp_ns);
      const double t = span > 0 ? (stamp_ns - w[i - 1].stamp_ns) / span : 0.0;
      *out = (1.0 - t) * w[i - 1].position_m + t * w[i].position_m;
      return true;
    }
  }
  return false;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s <floor mapping dir> <walk.txt[.gz]> [seconds]\n", argv[0]);
    return 2;
  }
  const double seconds = argc > 3 ? std::atof(argv[3]) : 60.0;
  std::string error;
  const auto map = emloc::localizer::LoadRadioFloor(argv[1], {}, &error);
  if (!map) {
    std::fprintf(stderr, "error: %s\n", error.c_str());
    return 1;
  }
  emloc::core::SensorTrace trace;
  if (!emloc::sensing::ReadIlcPathFile(argv[2], &trace, &error)) {
    std::fprintf(stderr, "error: %s\n", error.c_str());
    return 1;
  }
  if (trace.imu.empty() || trace.wifi.empty() || trace.waypoints.size() < 2) {
    std::fprintf(stderr, "error: %s has no IMU, WiFi or waypoints\n", argv[2]);
    return 1;
  }
  std::printf("map: %s\n", map->description.c_str());

  emloc::localizer::DeviceLocalizer device(*map, {});
  emloc::odometry::Pdr pdr;
  const int64_t end_ns = trace.imu.front().stamp_ns + static_cast<int64_t>(seconds * 1e9);
  size_t m = 0, s = 0;
  int steps = 0, scans = 0, bad_poses = 0;
  double last_error_m = NAN;
  std::string why;
  // Time order across the three streams: magnetometer and WiFi up to each IMU sample's stamp.
  for (const auto& imu : trace.imu) {
    if (imu.stamp_ns > end_ns) break;
    for (; m < trace.magnetic.size() && trace.magnetic[m].stamp_ns <= imu.stamp_ns; ++m) {
      pdr.AddMagnetic(trace.magnetic[m]);
      device.AddMagnetic(trace.magnetic[m], &why);
    }
    for (; s < trace.wifi.size() && trace.wifi[s].stamp_ns <= imu.stamp_ns; ++s) {
      if (!device.AddWifiScan(trace.wifi[s], &why)) continue;
      ++scans;
      if (!device.TakeNewEstimate()) continue;
      const auto pose = device.Pose();
      if (!pose.position.allFinite() || !pose.covariance_ros.allFinite()) ++bad_poses;
      Eigen::Vector2d truth;
      if (TruthAt(trace, trace.wifi[s].stamp_ns, &truth)) {
        last_error_m = (pose.position.head<2>() - truth).norm();
        std::printf("scan %2d: estimate (%.1f, %.1f) m, truth (%.1f, %.1f) m, error %.1f m, %s\n", scans,
                    pose.position.x(), pose.position.y(), truth.x(), truth.y(), last_error_m,
                    device.Status().message.c_str());
      }
    }
    if (const auto step = pdr.AddImu(imu)) {
      emloc::localizer::StepInput in;
      in.stamp_ns = step->event.stamp_ns;
      in.length_m = step->length_m;
      in.heading_rad = step->heading_map_rad;
      if (device.AddStep(in, &why)) ++steps;
    }
  }
  device.Flush();
  std::printf("%d steps, %d WiFi scans, %d non-finite poses, last error %.1f m\n", steps, scans, bad_poses,
              last_error_m);
  return device.started() && bad_poses == 0 && std::isfinite(last_error_m) ? 0 : 1;
}
