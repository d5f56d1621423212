#pragma once

// Runs the real `colmap` binary (Debian's 3.8: CPU only, no CUDA, no CGAL) for sparse SfM:
// feature_extractor -> sequential_matcher | exhaustive_matcher -> mapper [-> mapper with fixed
// intrinsics -> bundle_adjuster per model] (ColmapDriverOptions::mapper_intrinsics).
//
// Workspace layout (all paths under ColmapRunRequest::workspace):
//   database.db          COLMAP's feature/match database (recreated on every run)
//   sparse/0, sparse/1   the mapper's sub-models (binary), of the run that was kept
//   sparse_fixed/        the fixed-intrinsics run's models, while it is compared (then moved)
//   logs/<stage>.log     the full stdout+stderr of each stage, with the command line on top
//                        (bundle_adjuster_<model>.log per model)
// Each stage runs through fork/exec with QT_QPA_PLATFORM=offscreen and GPU use off. Progress is
// parsed from COLMAP's log lines ("Processed file [i/n]", "Matching block [i/n", "Processing image
// [i/n]", "Registering image #id (n)") and reported through a callback.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace emloc::mapping {

enum class ColmapMatcher {
  kAuto,        // exhaustive for <= exhaustive_max_images images, sequential otherwise
  kSequential,  // neighbours in file-name order (+ loop detection with a vocabulary tree)
  kExhaustive,  // all pairs
};
std::string ColmapMatcherName(ColmapMatcher matcher);
std::optional<ColmapMatcher> ColmapMatcherFromName(const std::string& name);

struct ColmapDriverOptions {
  // The colmap executable (a name is looked up in PATH).
  std::string colmap_binary = "colmap";
  // Threads for every stage (COLMAP's num_threads); >= 1.
  int num_threads = 2;

  // Feature extraction (SiftExtraction.*).
  // Maximum SIFT features per image; >= 100.
  int max_num_features = 8192;
  // Difference-of-Gaussian peak threshold; lower finds more features in low texture. > 0.
  double peak_threshold = 0.02 / 3.0;
  // Domain-size pooling (DSP-SIFT): better descriptors, slower.
  bool domain_size_pooling = false;
  // Affine-shaped feature frames: more robust to viewpoint change, slower.
  bool estimate_affine_shape = false;

  // Cameras (ImageReader.*): one camera shared by all images of a trace folder.
  bool single_camera = true;
  // COLMAP camera model name; one the map supports (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL,
  // RADIAL, OPENCV).
  std::string camera_model = "SIMPLE_RADIAL";

  // Matching.
  ColmapMatcher matcher = ColmapMatcher::kAuto;
  // kAuto chooses exhaustive up to this many images.
  int exhaustive_max_images = 40;
  // Sequential: each image is matched to the next `sequential_overlap` ones; >= 1.
  int sequential_overlap = 10;
  // Sequential loop detection, only when a vocabulary tree file is given (empty: off).
  std::string vocab_tree_path;

  // Mapper (Mapper.*).
  // Minimum triangulation angle of the initial pair (degrees); > 0. COLMAP's default is 16;
  // slow walks along a corridor need ~4.
  double init_min_tri_angle = 16.0;
  // Minimum inliers of the initial pair; >= 10. COLMAP's default is 100.
  int init_min_num_inliers = 100;
  // Sub-models with fewer registered images are discarded; >= 2.
  int min_model_size = 10;
  // How the mapper treats the intrinsics it starts from (camera_params, or COLMAP's guess of
  // 1.2 x max(width, height) for the focal length):
  //   kRefine           COLMAP's schedule: refined in every bundle adjustment from the first
  //                     pair on. A two-view adjustment of a forward-moving walk with little
  //                     parallax can drag the focal length far off, after which no third image
  //                     registers (the mapper restarts from pair after pair).
  //   kFixedThenRefine  held fixed while the models grow, then refined once per model by
  //                     `colmap bundle_adjuster`.
  //   kAuto             kRefine; when its largest model holds fewer than retry_below_fraction of
  //                     the images (or its run fails outright), the mapper runs again with
  //                     kFixedThenRefine and the result with more registered images is kept.
  //   kFixed            camera_params (required) held throughout, never refined: a calibrated
  //                     camera (a recorded session's CameraInfo), so that the map's 3D points
  //                     agree with the intrinsics the device sends with its queries.
  enum class Intrinsics { kRefine, kFixedThenRefine, kAuto, kFixed };
  Intrinsics mapper_intrinsics = Intrinsics::kAuto;
  // In (0, 1].
  double retry_below_fraction = 0.9;
  // Known intrinsics in COLMAP's parameter order for camera_model (e.g. SIMPLE_RADIAL
  // "f,cx,cy,k"), given to ImageReader.camera_params; empty: unknown (COLMAP guesses).
  std::string camera_params;

  // Explains the first invalid field in *error.
  bool Check(std::string* error) const;
};

// Stage names, in order, as used for logs and the timing table.
inline constexpr const char* kStageFeatures = "feature_extractor";
inline constexpr const char* kStageMatching = "matcher";
inline constexpr const char* kStageMapper = "mapper";
// The second mapper run of Intrinsics::kAuto / the one of kFixedThenRefine, and its final
// adjustment with the intrinsics free.
inline constexpr const char* kStageMapperFixed = "mapper_fixed_intrinsics";
inline constexpr const char* kStageBundleAdjuster = "bundle_adjuster";

std::string IntrinsicsName(ColmapDriverOptions::Intrinsics intrinsics);
std::optional<ColmapDriverOptions::Intrinsics> IntrinsicsFromName(const std::string& name);

struct ColmapStageResult {
  std::string stage;            // kStage*
  std::string command;          // the command line run (shell-quoted for reading)
  std::filesystem::path log;    // WS/logs/<stage>.log
  int exit_code = -1;           // -signal when killed
  double seconds = 0.0;
  // A short summary for the timing table ("largest model 250 images"); may be empty.
  std::string detail;
};

struct ColmapRunRequest {
  // Root passed as COLMAP's --image_path; image names in the model are relative to it.
  std::filesystem::path image_root;
  // Number of images under image_root (decides kAuto; only used for the choice and progress).
  size_t num_images = 0;
  std::filesystem::path workspace;
};

struct ColmapRunResult {
  bool ok = false;
  // One line: stage, numbers and the log path.
  std::string error;
  std::vector<ColmapStageResult> stages;
  ColmapMatcher matcher_used = ColmapMatcher::kSequential;
  std::filesystem::path database;    // WS/database.db
  std::filesystem::path sparse_dir;  // WS/sparse
  // From the logs: images whose features were extracted, and images registered in the last
  // "Registering image" lines of the mapper (the best sub-model's count).
  size_t num_features_images = 0;
  size_t max_registered_images = 0;
  bool no_initial_pair = false;
  // The mapper run whose models are in sparse_dir: "refine" or "fixed-then-refine".
  std::string intrinsics_used;
};

// A progress message: the stage and a short line ("features 12/40").
using ColmapProgressCallback = std::function<void(const std::string& stage, const std::string& message)>;

class ColmapDriver {
 public:
  // Throws std::invalid_argument when options.Check fails.
  explicit ColmapDriver(ColmapDriverOptions options);

  // Runs the stages; removes a previous database and sparse folder in the workspace first.
  // Never throws on COLMAP failures: they come back in the result.
  ColmapRunResult Run(const ColmapRunRequest& request,
                      const ColmapProgressCallback& progress = nullptr) const;

  // The argument vectors of each stage (tests check them without running COLMAP).
  std::vector<std::string> FeatureExtractorArgs(const ColmapRunRequest& request) const;
  std::vector<std::string> MatcherArgs(const ColmapRunRequest& request, ColmapMatcher matcher) const;
  // fixed_intrinsics: the kFixedThenRefine run, writing its models under `output`.
  std::vector<std::string> MapperArgs(const ColmapRunRequest& request, bool fixed_intrinsics = false,
                                      const std::filesystem::path& output = {}) const;
  // The final adjustment of one model folder (in place) with the intrinsics free.
  std::vector<std::string> BundleAdjusterArgs(const std::filesystem::path& model) const;
  ColmapMatcher ChooseMatcher(size_t num_images) const;

  const ColmapDriverOptions& options() const { return options_; }

 private:
  ColmapDriverOptions options_;
};

// Runs `args` (args[0] looked up in PATH) with `env_overrides` ("NAME=value") added to the
// environment, writing stdout+stderr to `log` (after a header line with the command) and passing
// each output line to `on_line`. Returns the exit code (-signal when killed, 127 when it cannot
// start). The child is SIGKILLed when this process dies (PR_SET_PDEATHSIG), so a killed build
// leaves no colmap behind, even one that prints nothing for a while. Used by the driver; public
// for tests.
int RunLoggedProcess(const std::vector<std::string>& args,
                     const std::vector<std::string>& env_overrides,
                     const std::filesystem::path& log,
                     const std::function<void(const std::string&)>& on_line, std::string* error);

}  // namespace emloc::mapping
