// camera: frames from an OpenCV VideoCapture (a camera by device index, a video file, or an image
// sequence pattern such as data/sample/corridor_floor1/frame%05d.jpg), published as one device's
// sensor_msgs/CompressedImage (JPEG) and sensor_msgs/CameraInfo at a fixed rate.
//
// Parameters:
//   source              device index ("0"), video file, or printf-style image pattern (required)
//   rate_hz             frames per second published (default 2); a file is read at this rate
//   jpeg_quality        1..100 (default 90)
//   max_width           frames wider than this are scaled down, 0 = never (default 1280)
//   fx, fy, cx, cy      intrinsics of the SOURCE frames in pixels (ROS convention: the centre of
//                       the top-left pixel at 0, 0); scaled with the frame. Without them: fx = fy =
//                       the frame width (about 53 degrees horizontal field of view) and the
//                       centre, with a warning (a guess, not a calibration)
//   loop                restart a file at its end (default false)
//   shutdown_when_done  end the launch at the end of a file (default false)
//   topic_prefix        default "emloc"; topics <prefix>/<device>/image/compressed, camera_info
//
// A source that cannot be opened fails Configure with one line.

#include <chrono>
#include <cmath>
#include <filesystem>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core/utils/logger.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "sensor_msgs.h"

namespace emloc::sensing {
namespace {

namespace fs = std::filesystem;
using runtime::Status;

struct CameraOptions {
  std::string source;                                       // index, file or pattern
  double rate_hz = 2.0;                                     // frames per second
  int jpeg_quality = 90;                                    // JPEG quality 1..100
  int max_width = 1280;                                     // scale down wider frames; 0 = off
  std::optional<double> fx, fy, cx, cy;                     // source intrinsics (pixels)
  bool loop = false;                                        // restart a file at its end
  bool shutdown_when_done = false;                          // end the launch at the end
  std::string topic_prefix = runtime::kDefaultTopicPrefix;  // topic namespace

  bool Check(std::string* error) const {
    auto fail = [error](const std::string& why) {
      *error = why;
      return false;
    };
    if (source.empty()) return fail("source must name a camera index, a video file or an image pattern");
    if (!(rate_hz > 0.0 && rate_hz <= 120.0)) return fail("rate_hz must be in (0, 120]");
    if (jpeg_quality < 1 || jpeg_quality > 100) return fail("jpeg_quality must be in [1, 100]");
    if (max_width < 0) return fail("max_width must be >= 0");
    const int given = fx.has_value() + fy.has_value() + cx.has_value() + cy.has_value();
    if (given != 0 && given != 4) return fail("fx, fy, cx, cy go together (all four or none)");
    if (given == 4 && !(*fx > 0.0 && *fy > 0.0 && std::isfinite(*cx) && std::isfinite(*cy))) {
      return fail("fx and fy must be > 0, cx and cy finite");
    }
    if (topic_prefix.empty()) return fail("topic_prefix must not be empty");
    return true;
  }
};

bool IsDeviceIndex(const std::string& s) {
  return !s.empty() && s.size() < 4 && s.find_first_not_of("0123456789") == std::string::npos;
}

class Camera : public runtime::Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    p.Require("source", &options_.source);
    p.Get("rate_hz", &options_.rate_hz);
    p.Get("jpeg_quality", &options_.jpeg_quality);
    p.Get("max_width", &options_.max_width);
    for (auto [key, field] : {std::pair{"fx", &options_.fx}, std::pair{"fy", &options_.fy},
                              std::pair{"cx", &options_.cx}, std::pair{"cy", &options_.cy}}) {
      double v = 0.0;
      if (p.Get(key, &v)) *field = v;
    }
    p.Get("loop", &options_.loop);
    p.Get("shutdown_when_done", &options_.shutdown_when_done);
    p.Get("topic_prefix", &options_.topic_prefix);
    if (!p.status().ok()) return p.status();
    std::string error;
    if (!options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
    if (device_id().empty()) return Status::Error("camera '" + name() + "' needs a device_id");

    // OpenCV's own warnings about a missing file would add lines to our one-line error.
    cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_ERROR);
    const std::string& source = options_.source;
    const std::string prefix = "camera '" + name() + "': cannot open source '" + source + "'";
    if (IsDeviceIndex(source)) {
      is_file_ = false;
      capture_.open(std::stoi(source));
      if (!capture_.isOpened()) return Status::Error(prefix + " (no such camera device)");
    } else {
      is_file_ = true;
      std::error_code ec;
      const bool pattern = source.find('%') != std::string::npos;
      const fs::path dir = fs::path(source).parent_path();
      if (!pattern && !fs::is_regular_file(source, ec)) return Status::Error(prefix + " (no such file)");
      if (pattern && !dir.empty() && !fs::is_directory(dir, ec)) return Status::Error(prefix + " (no such directory)");
      capture_.open(source, pattern ? cv::CAP_IMAGES : cv::CAP_ANY);
      if (!capture_.isOpened()) return Status::Error(prefix + " (not a readable video or image sequence)");
    }
    // The first frame fixes the size (and proves the source delivers frames).
    if (!capture_.read(first_) || first_.empty()) return Status::Error(prefix + " (no frame)");
    width_ = first_.cols;
    height_ = first_.rows;
    scale_ = (options_.max_width > 0 && width_ > options_.max_width)
                 ? static_cast<double>(options_.max_width) / width_ : 1.0;
    if (!options_.fx) {
      options_.fx = options_.fy = static_cast<double>(width_);
      options_.cx = (width_ - 1) / 2.0;
      options_.cy = (height_ - 1) / 2.0;
      LogWarn("no intrinsics given (fx fy cx cy): assuming fx = fy = " + std::to_string(width_) +
              " px and the image centre, a guess that makes poses approximate");
    }

    const std::string& pre = options_.topic_prefix;
    image_writer_.emplace(participant(), runtime::RosTopicName(runtime::ImageTopic(pre, device_id())),
                          runtime::QosProfile::State(runtime::kImageDepth));
    info_writer_.emplace(participant(), runtime::RosTopicName(runtime::CameraInfoTopic(pre, device_id())),
                         runtime::QosProfile::State(runtime::kStateDepth));
    LogInfo("source '" + source + "': " + std::to_string(width_) + "x" + std::to_string(height_) +
            (scale_ < 1.0 ? " scaled to width " + std::to_string(options_.max_width) : std::string()) +
            ", " + std::to_string(options_.rate_hz) + " Hz");
    return Status::Ok();
  }

  Status OnActivate() override {
    done_ = false;
    StartTimer(std::chrono::duration_cast<std::chrono::nanoseconds>(
                   std::chrono::duration<double>(1.0 / options_.rate_hz)),
               [this] { Tick(); });
    return Status::Ok();
  }

  Status OnDeactivate() override {
    LogInfo("published " + std::to_string(published_) + " frames");
    return Status::Ok();
  }

  Status OnCleanup() override {
    image_writer_.reset();
    info_writer_.reset();
    capture_.release();
    return Status::Ok();
  }

 private:
  void Tick() {
    if (done_) return;
    cv::Mat frame;
    if (!first_.empty()) {
      frame = first_;
      first_ = cv::Mat();
    } else if (!capture_.read(frame) || frame.empty()) {
      if (is_file_ && options_.loop) {
        capture_.set(cv::CAP_PROP_POS_FRAMES, 0);
        if (!capture_.read(frame) || frame.empty()) frame = cv::Mat();
      }
      if (frame.empty()) {
        done_ = true;
        LogInfo("end of source after " + std::to_string(published_) + " frames");
        if (options_.shutdown_when_done) RequestShutdown("camera source ended");
        return;
      }
    }
    if (frame.cols != width_ || frame.rows != height_) {
      LogWarn("frame size changed to " + std::to_string(frame.cols) + "x" + std::to_string(frame.rows) + ", skipped");
      return;
    }
    if (scale_ < 1.0) cv::resize(frame, frame, cv::Size(), scale_, scale_, cv::INTER_AREA);
    std::vector<uint8_t> jpeg;
    if (!cv::imencode(".jpg", frame, jpeg, {cv::IMWRITE_JPEG_QUALITY, options_.jpeg_quality})) {
      LogError("JPEG encoding failed");
      return;
    }
    const int64_t now_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(
                               std::chrono::system_clock::now().time_since_epoch()).count();
    std::string frame_id = device_id() + "/camera";
    std::string format = "jpeg";
    sensor_msgs_msg_dds__CompressedImage_ image{};
    image.header.stamp = runtime::ToRosTime(now_ns);
    image.header.frame_id = frame_id.data();
    image.format = format.data();
    image.data._buffer = jpeg.data();
    image.data._length = static_cast<uint32_t>(jpeg.size());
    image.data._maximum = image.data._length;

    // Intrinsics scale with the image; ROS pixel centres (0 at the first pixel's centre).
    const double s = scale_;
    const double fx = *options_.fx * s, fy = *options_.fy * s;
    const double cx = (*options_.cx + 0.5) * s - 0.5, cy = (*options_.cy + 0.5) * s - 0.5;
    std::string model = "plumb_bob";
    double d[5] = {0, 0, 0, 0, 0};
    sensor_msgs_msg_dds__CameraInfo_ info{};
    info.header = image.header;
    info.width = static_cast<uint32_t>(frame.cols);
    info.height = static_cast<uint32_t>(frame.rows);
    info.distortion_model = model.data();
    info.d._buffer = d;
    info.d._length = 5;
    info.d._maximum = 5;
    const double k[9] = {fx, 0, cx, 0, fy, cy, 0, 0, 1};
    std::copy(k, k + 9, info.k);
    const double r[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    std::copy(r, r + 9, info.r);
    const double proj[12] = {fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0};
    std::copy(proj, proj + 12, info.p);
    info_writer_->WriteChecked(info);
    if (image_writer_->WriteChecked(image)) ++published_;
  }

  CameraOptions options_;
  cv::VideoCapture capture_;
  cv::Mat first_;
  bool is_file_ = true;
  int width_ = 0;
  int height_ = 0;
  double scale_ = 1.0;
  bool done_ = false;
  uint64_t published_ = 0;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__CompressedImage_>> image_writer_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__CameraInfo_>> info_writer_;
};

}  // namespace
}  // namespace emloc::sensing

EMLOC_REGISTER_COMPONENT(emloc::sensing::Camera, "camera")
