#pragma once

// `emloc_map build --session DIR`: a recorded session (the sensor_recorder's folder,
// components/sensing/session_writer.h: trace.emtrace + images/) as mapping input. Its images are
// a trace of the SfM build like an image folder; then two steps only a session allows:
//   scale         metres per SfM unit fitted to the session's wheel odometry, or to the PDR steps
//                 of its IMU (session_scale.h), over the registered frames of the session, with
//                 its uncertainty and source, for the graph builder (ScaleSpec)
//   fingerprints  the session's WiFi scans and magnetometer samples placed on its registered
//                 frames by stamp and attached to their nodes as MEASURED fingerprints
//                 (session_fingerprints.h); the map records them as measured (format version 4)
// A frame's stamp is its IMAGE record's (the trace names every frame it recorded); frames
// without one, and records without their file, are counted, never fatal. No DDS.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "emloc/core/map.h"
#include "emloc/core/sensor_trace.h"
#include "emloc/mapping/colmap_model.h"
#include "emloc/mapping/graph_builder.h"
#include "emloc/mapping/session_fingerprints.h"
#include "emloc/mapping/session_scale.h"
#include "emloc/odometry/pdr.h"

namespace emloc::mapping {

struct SessionInput {
  std::filesystem::path dir;
  std::string folder;  // the session's trace folder in the build (set by the pipeline's scan)
  core::SensorTrace trace;
  std::map<std::string, int64_t> stamp_of_image;  // image file name (no folder) -> IMAGE stamp
  size_t images_missing = 0;  // IMAGE records whose file is not in DIR/images
};

// Reads DIR/trace.emtrace and indexes its IMAGE records. False with a one-line `error` when the
// trace is missing or unreadable, or names no image in DIR/images.
bool LoadSession(const std::filesystem::path& dir, SessionInput* session, std::string* error);

// The session's image folder.
std::filesystem::path SessionImageDir(const std::filesystem::path& dir);

// A walking session's PDR when the walker has no model of their own: the step-length model
// calibrated on ILC (odometry::IlcSite1F3StepLength); the build's default and emloc_eval session's.
odometry::PdrOptions DefaultSessionPdr();

// The build's fingerprint options when the walker has no model of their own: the defaults, with
// a walker's holes bridged along DefaultSessionPdr() (what the pipeline sets from its session_pdr).
SessionFingerprintOptions DefaultSessionFingerprints();

// The map's nodes of `session` (of trace `trace_id`; kInvalidId: of any trace) whose image has an
// IMAGE record, with those stamps, in the map's order; the others are counted.
struct SessionFrames {
  std::vector<core::Node> nodes;
  std::vector<NodeStamp> stamps;  // per node
  size_t nodes_of_trace = 0;      // stamped or not
};
SessionFrames FramesOfSession(const core::Map& map, const SessionInput& session, uint32_t trace_id);

// The sessions' camera in COLMAP's terms, from their CameraInfo records (ROS pixel centres
// moved by +0.5 to COLMAP's): no distortion -> SIMPLE_PINHOLE (fx = fy) or PINHOLE; plumb_bob
// with k1 only -> SIMPLE_RADIAL, k1 and k2 -> RADIAL (both with fx = fy), k1, k2, p1, p2 ->
// OPENCV. nullopt with *why when a session has none, the records disagree (size, K,
// distortion), or the model has no COLMAP equivalent (k3, another distortion model).
struct SessionCamera {
  std::string model;   // COLMAP's name
  std::string params;  // in COLMAP's order, comma-separated
  std::string detail;  // one line for the build's progress
};
std::optional<SessionCamera> SessionColmapCamera(const std::vector<SessionInput>& sessions, std::string* why);

struct SessionScaleResult {
  ScaleSpec spec;           // kOdometry or kPdr with the fitted metres per unit and sigma
  std::string detail;       // one line: source, value, sigma, windows, frames
};

// The scale of `models` from the sessions' registered frames (image names "<folder>/<file>"):
// each session with odometry fits to it, one without but with an IMU to its PDR steps
// (odometry::RunPdr with `pdr`, e.g. the step-length model calibrated on ILC,
// odometry::IlcSite1F3StepLength); several sessions are
// combined by inverse-variance weighting. nullopt with `error` when no session gives a fit (no
// odometry or IMU, too few registered frames or windows).
std::optional<SessionScaleResult> FitSessionScale(const std::vector<ColmapModel>& models,
                                                  const std::vector<SessionInput>& sessions,
                                                  const SessionScaleOptions& options, const odometry::PdrOptions& pdr,
                                                  std::string* error);

struct SessionFingerprintSummary {
  size_t nodes = 0;              // nodes of the sessions' traces
  size_t nodes_without_stamp = 0;
  size_t nodes_with_wifi = 0, nodes_with_magnetic = 0;
  size_t scans = 0, scans_attached = 0;
  size_t duplicate_stamps = 0;   // magnetometer samples and scans with a stamp seen before: skipped
  std::string detail;            // one line for the build's progress and the map's provenance
};

// Attaches the sessions' measured fingerprints to the map's nodes of their traces (a node's WiFi
// and magnetic parts are replaced, its BoW kept; source kMeasured) and records the settings in
// the metadata. Needs a metric map (units "m"). False with `error` otherwise, or when no node
// of a session has a stamp.
bool AttachSessionFingerprints(core::Map* map, const std::vector<SessionInput>& sessions,
                               const SessionFingerprintOptions& options, SessionFingerprintSummary* summary,
                               std::string* error);

}  // namespace emloc::mapping
