#pragma once

// Test helpers shared by the server component tests: components created in-process from the
// registry, owned copies of DDS samples, an inbox that waits for them, and MatchRequest samples
// built from owned data.

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <fstream>
#include <functional>
#include <iterator>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "emloc/core/camera.h"
#include "emloc/matcher/features.h"
#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/parameters.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc.h"

namespace emloc::server::testing {

using Clock = std::chrono::steady_clock;

inline std::vector<uint8_t> ReadBytes(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// A registered component, created with its parameters as YAML text; nullptr (and a gtest
// failure) when the type is unknown or the YAML is broken.
inline std::unique_ptr<runtime::Component> MakeComponent(
    const std::string& type, const std::string& device, std::shared_ptr<runtime::Participant> participant,
    const std::string& yaml) {
  runtime::ComponentContext context;
  context.name = type + "_under_test";
  context.type = type;
  context.device_id = device;
  context.participant = std::move(participant);
  std::string error;
  if (!runtime::Parameters::FromYamlText(yaml, "test.yaml", context.name, &context.parameters, &error)) {
    ADD_FAILURE() << error;
    return nullptr;
  }
  auto component = runtime::ComponentRegistry::Global().Create(type, std::move(context), &error);
  if (!component) ADD_FAILURE() << error;
  return component;
}

template <typename T>
class Inbox {
 public:
  void Push(T item) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      items_.push_back(std::move(item));
    }
    cv_.notify_all();
  }
  // Waits until `pred` holds for the items; false on timeout.
  bool WaitUntil(const std::function<bool(const std::vector<T>&)>& pred,
                 std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
    std::unique_lock<std::mutex> lock(mutex_);
    return cv_.wait_for(lock, timeout, [&] { return pred(items_); });
  }
  bool WaitForCount(size_t n, std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
    return WaitUntil([n](const std::vector<T>& v) { return v.size() >= n; }, timeout);
  }
  std::vector<T> items() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return items_;
  }

 private:
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<T> items_;
};

struct ResultCopy {
  std::string device_id;
  uint64_t request_id = 0;
  bool success = false;
  std::string failure;
  uint32_t num_matches = 0;
  uint32_t num_inliers = 0;
  std::vector<uint32_t> node_ids;
  double position[3] = {0, 0, 0};
  double orientation[4] = {0, 0, 0, 1};  // x y z w
  double covariance[36] = {};
  float extract_ms = 0, match_ms = 0, ransac_ms = 0;
  Clock::time_point arrived;
  dds_instance_handle_t writer = 0;  // which matcher answered (the sample info's publication handle)
};

inline ResultCopy Copy(const emloc_msg_dds__MatchResult_& r, const dds_sample_info_t* info = nullptr) {
  ResultCopy c;
  c.device_id = r.device_id;
  c.request_id = r.request_id;
  c.success = r.success;
  c.failure = r.failure;
  c.num_matches = r.num_matches;
  c.num_inliers = r.num_inliers;
  c.node_ids.assign(r.node_ids._buffer, r.node_ids._buffer + r.node_ids._length);
  const auto& p = r.world_from_camera.pose;
  c.position[0] = p.position.x;
  c.position[1] = p.position.y;
  c.position[2] = p.position.z;
  c.orientation[0] = p.orientation.x;
  c.orientation[1] = p.orientation.y;
  c.orientation[2] = p.orientation.z;
  c.orientation[3] = p.orientation.w;
  std::copy(r.world_from_camera.covariance, r.world_from_camera.covariance + 36, c.covariance);
  c.extract_ms = r.extract_ms;
  c.match_ms = r.match_ms;
  c.ransac_ms = r.ransac_ms;
  c.arrived = Clock::now();
  if (info != nullptr) c.writer = info->publication_handle;
  return c;
}

// The owned data of one MatchRequest; Sample() points into it (keep it alive while writing).
struct RequestData {
  std::string device_id = "phone";
  uint64_t request_id = 1;
  std::string map_id;
  std::vector<uint32_t> node_ids;
  std::vector<uint8_t> image;
  std::string format = "jpeg";
  uint32_t width = 0, height = 0;
  double k[9] = {0, 0, 0, 0, 0, 0, 0, 0, 1};
  std::string distortion_model = "plumb_bob";
  std::vector<double> d = {0, 0, 0, 0, 0};
  uint32_t min_inliers = 8;
  std::string frame_id = "phone/camera";
  // Features from the device (MatchRequest.features); empty: none.
  uint32_t features_width = 0, features_height = 0;
  std::vector<float> keypoints;  // x, y pairs
  std::vector<uint8_t> descriptors;

  // The camera of a map (core::ToRosCamera) as the request's CameraInfo.
  void SetCamera(const core::RosCamera& camera) {
    std::copy(camera.k, camera.k + 9, k);
    width = camera.width;
    height = camera.height;
    distortion_model = camera.distortion_model;
    d = camera.d;
  }

  // Sends these features (extracted here, as a device would) instead of the image.
  void SetFeatures(const matcher::QueryFeatures& f) {
    image.clear();
    features_width = static_cast<uint32_t>(f.image_width);
    features_height = static_cast<uint32_t>(f.image_height);
    keypoints.clear();
    for (const Eigen::Vector2d& k : f.keypoints) {
      keypoints.push_back(static_cast<float>(k.x()));
      keypoints.push_back(static_cast<float>(k.y()));
    }
    descriptors.assign(f.descriptors.data, f.descriptors.data + f.descriptors.total());
  }

  void SetPinhole(double fx, double fy, double cx, double cy, uint32_t w, uint32_t h) {
    std::fill(k, k + 9, 0.0);
    k[0] = fx;
    k[2] = cx;
    k[4] = fy;
    k[5] = cy;
    k[8] = 1.0;
    width = w;
    height = h;
  }

  emloc_msg_dds__MatchRequest_ Sample() {
    emloc_msg_dds__MatchRequest_ s{};
    runtime::CopyBounded(device_id, s.device_id);
    s.request_id = request_id;
    s.header.stamp = runtime::ToRosTime(1700000000000000000LL + static_cast<int64_t>(request_id) * 1000000);
    s.header.frame_id = frame_id.data();
    runtime::CopyBounded(map_id, s.map_id);
    s.node_ids._buffer = node_ids.data();
    s.node_ids._length = static_cast<uint32_t>(node_ids.size());
    s.node_ids._maximum = s.node_ids._length;
    s.image.header = s.header;
    s.image.format = format.data();
    s.image.data._buffer = image.data();
    s.image.data._length = static_cast<uint32_t>(image.size());
    s.image.data._maximum = s.image.data._length;
    s.camera_info.header = s.header;
    s.camera_info.width = width;
    s.camera_info.height = height;
    s.camera_info.distortion_model = distortion_model.data();
    s.camera_info.d._buffer = d.data();
    s.camera_info.d._length = static_cast<uint32_t>(d.size());
    s.camera_info.d._maximum = s.camera_info.d._length;
    std::copy(k, k + 9, s.camera_info.k);
    s.camera_info.r[0] = s.camera_info.r[4] = s.camera_info.r[8] = 1.0;
    s.camera_info.p[0] = k[0];
    s.camera_info.p[2] = k[2];
    s.camera_info.p[5] = k[4];
    s.camera_info.p[6] = k[5];
    s.camera_info.p[10] = 1.0;
    s.min_inliers = min_inliers;
    s.features.image_width = features_width;
    s.features.image_height = features_height;
    runtime::BorrowSequence(keypoints, &s.features.keypoints);
    runtime::BorrowSequence(descriptors, &s.features.descriptors);
    return s;
  }
};

// Results of one device and request id.
inline const ResultCopy* Find(const std::vector<ResultCopy>& results, const std::string& device,
                              uint64_t request_id) {
  for (const ResultCopy& r : results) {
    if (r.device_id == device && r.request_id == request_id) return &r;
  }
  return nullptr;
}

}  // namespace emloc::server::testing
