#include "emloc/mapping/colmap_driver.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <regex>
#include <sstream>
#include <stdexcept>

#include "emloc/mapping/colmap_model.h"
#include "emloc/core/format.h"

extern char** environ;

namespace emloc::mapping {
namespace {

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

std::string Bool(bool b) { return b ? "1" : "0"; }

std::string ShellQuote(const std::vector<std::string>& args) {
  std::string out;
  for (const std::string& a : args) {
    if (!out.empty()) out += ' ';
    if (!a.empty() && a.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                          "0123456789_-./=:,+") == std::string::npos) {
      out += a;
    } else {
      out += '\'';
      for (char c : a) out += (c == '\'') ? std::string("'\\''") : std::string(1, c);
      out += '\'';
    }
  }
  return out;
}

// COLMAP camera models the map (core::Camera) can hold.
bool IsSupportedCameraModel(const std::string& name) {
  return name == "SIMPLE_PINHOLE" || name == "PINHOLE" || name == "SIMPLE_RADIAL" ||
         name == "RADIAL" || name == "OPENCV";
}

// Rate-limits progress messages to one per `period` per stage, plus the last.
class Throttle {
 public:
  bool Ready() {
    const auto now = std::chrono::steady_clock::now();
    if (now - last_ < std::chrono::seconds(5)) return false;
    last_ = now;
    return true;
  }

 private:
  std::chrono::steady_clock::time_point last_{};
};

}  // namespace

std::string ColmapMatcherName(ColmapMatcher matcher) {
  switch (matcher) {
    case ColmapMatcher::kAuto:
      return "auto";
    case ColmapMatcher::kSequential:
      return "sequential";
    case ColmapMatcher::kExhaustive:
      return "exhaustive";
  }
  return "unknown";
}

std::optional<ColmapMatcher> ColmapMatcherFromName(const std::string& name) {
  if (name == "auto") return ColmapMatcher::kAuto;
  if (name == "sequential") return ColmapMatcher::kSequential;
  if (name == "exhaustive") return ColmapMatcher::kExhaustive;
  return std::nullopt;
}

std::string IntrinsicsName(ColmapDriverOptions::Intrinsics intrinsics) {
  switch (intrinsics) {
    case ColmapDriverOptions::Intrinsics::kRefine:
      return "refine";
    case ColmapDriverOptions::Intrinsics::kFixedThenRefine:
      return "fixed-then-refine";
    case ColmapDriverOptions::Intrinsics::kAuto:
      return "auto";
    case ColmapDriverOptions::Intrinsics::kFixed:
      return "fixed";
  }
  return "unknown";
}

std::optional<ColmapDriverOptions::Intrinsics> IntrinsicsFromName(const std::string& name) {
  if (name == "refine") return ColmapDriverOptions::Intrinsics::kRefine;
  if (name == "fixed-then-refine") return ColmapDriverOptions::Intrinsics::kFixedThenRefine;
  if (name == "auto") return ColmapDriverOptions::Intrinsics::kAuto;
  if (name == "fixed") return ColmapDriverOptions::Intrinsics::kFixed;
  return std::nullopt;
}

bool ColmapDriverOptions::Check(std::string* error) const {
  if (colmap_binary.empty()) return SetError(error, "colmap_binary is empty");
  if (num_threads < 1) return SetError(error, "num_threads must be >= 1");
  if (max_num_features < 100) return SetError(error, "max_num_features must be >= 100");
  if (!(peak_threshold > 0.0) || !(peak_threshold < 1.0)) {
    return SetError(error, "peak_threshold must be in (0, 1), got " + core::Num(peak_threshold, 17));
  }
  if (!IsSupportedCameraModel(camera_model)) {
    return SetError(error, "camera_model \"" + camera_model +
                               "\" is not one of SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, "
                               "RADIAL, OPENCV");
  }
  if (exhaustive_max_images < 2) return SetError(error, "exhaustive_max_images must be >= 2");
  if (sequential_overlap < 1) return SetError(error, "sequential_overlap must be >= 1");
  if (!vocab_tree_path.empty() && !std::filesystem::is_regular_file(vocab_tree_path)) {
    return SetError(error, "vocab_tree_path " + vocab_tree_path + " is not a file");
  }
  if (!(init_min_tri_angle > 0.0) || !(init_min_tri_angle < 90.0)) {
    return SetError(error, "init_min_tri_angle must be in (0, 90) degrees, got " +
                               core::Num(init_min_tri_angle, 17));
  }
  if (init_min_num_inliers < 10) return SetError(error, "init_min_num_inliers must be >= 10");
  if (min_model_size < 2) return SetError(error, "min_model_size must be >= 2");
  if (!(retry_below_fraction > 0.0) || !(retry_below_fraction <= 1.0)) {
    return SetError(error, "retry_below_fraction must be in (0, 1], got " + core::Num(retry_below_fraction, 17));
  }
  if (mapper_intrinsics == Intrinsics::kFixed && camera_params.empty()) {
    return SetError(error, "intrinsics fixed needs camera_params (the camera's calibration)");
  }
  if (!camera_params.empty()) {
    // Comma-separated finite numbers; COLMAP checks the count against the model.
    std::stringstream in(camera_params);
    std::string item;
    size_t count = 0;
    while (std::getline(in, item, ',')) {
      char* end = nullptr;
      const double v = std::strtod(item.c_str(), &end);
      if (item.empty() || end != item.c_str() + item.size() || !std::isfinite(v)) {
        return SetError(error, "camera_params \"" + camera_params + "\": \"" + item + "\" is not a number");
      }
      ++count;
    }
    if (count == 0 || camera_params.back() == ',') {
      return SetError(error, "camera_params \"" + camera_params + "\" is not a comma-separated list of numbers");
    }
  }
  return true;
}

int RunLoggedProcess(const std::vector<std::string>& args,
                     const std::vector<std::string>& env_overrides,
                     const std::filesystem::path& log,
                     const std::function<void(const std::string&)>& on_line, std::string* error) {
  if (args.empty()) {
    SetError(error, "no command");
    return 127;
  }
  std::ofstream log_file(log, std::ios::trunc);
  if (!log_file) {
    SetError(error, log.string() + ": cannot write the log");
    return 127;
  }
  log_file << "$ " << ShellQuote(args) << "\n" << std::flush;

  // Environment: ours with the overrides replacing same-named entries.
  std::vector<std::string> env_strings;
  for (char** e = environ; e && *e; ++e) {
    const std::string entry = *e;
    bool overridden = false;
    for (const std::string& o : env_overrides) {
      const std::string key = o.substr(0, o.find('=') + 1);
      if (entry.compare(0, key.size(), key) == 0) overridden = true;
    }
    if (!overridden) env_strings.push_back(entry);
  }
  for (const std::string& o : env_overrides) env_strings.push_back(o);
  std::vector<char*> envp, argv;
  for (std::string& e : env_strings) envp.push_back(e.data());
  envp.push_back(nullptr);
  std::vector<std::string> args_copy = args;
  for (std::string& a : args_copy) argv.push_back(a.data());
  argv.push_back(nullptr);

  // The program as execvp would find it (searched in the PATH of this process), resolved here so
  // the child only makes async-signal-safe calls between fork and exec.
  std::string program = args[0];
  if (program.find('/') == std::string::npos) {
    const char* path_env = std::getenv("PATH");
    std::stringstream dirs(path_env ? path_env : "/usr/local/bin:/usr/bin:/bin");
    std::string dir;
    while (std::getline(dirs, dir, ':')) {
      const std::string candidate = (dir.empty() ? std::string(".") : dir) + "/" + args[0];
      if (access(candidate.c_str(), X_OK) == 0) {
        program = candidate;
        break;
      }
    }
  }
  auto cannot_start = [&](int err) {
    const std::string message = "cannot start " + args[0] + ": " + std::strerror(err);
    log_file << message << "\n";
    SetError(error, message);
    return 127;
  };

  int pipe_fds[2];
  if (pipe2(pipe_fds, O_CLOEXEC) != 0) {
    SetError(error, std::string("pipe: ") + std::strerror(errno));
    return 127;
  }
  // A failed exec reports its errno through this pipe; a successful one closes it (O_CLOEXEC).
  int exec_fds[2];
  if (pipe2(exec_fds, O_CLOEXEC) != 0) {
    close(pipe_fds[0]);
    close(pipe_fds[1]);
    SetError(error, std::string("pipe: ") + std::strerror(errno));
    return 127;
  }
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) {
    const int err = errno;
    for (int fd : {pipe_fds[0], pipe_fds[1], exec_fds[0], exec_fds[1]}) close(fd);
    return cannot_start(err);
  }
  if (pid == 0) {
    // The child: killed when the process that started it dies (even by SIGKILL), so an
    // interrupted build never leaves a colmap writing into its workspace.
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (getppid() != parent) _exit(127);
    const int in = open("/dev/null", O_RDONLY);
    if (in >= 0) dup2(in, 0);
    dup2(pipe_fds[1], 1);
    dup2(pipe_fds[1], 2);
    execve(program.c_str(), argv.data(), envp.data());
    const int err = errno;
    ssize_t ignored = write(exec_fds[1], &err, sizeof(err));
    (void)ignored;
    _exit(127);
  }
  close(pipe_fds[1]);
  close(exec_fds[1]);
  int exec_errno = 0;
  ssize_t got;
  do {
    got = read(exec_fds[0], &exec_errno, sizeof(exec_errno));
  } while (got < 0 && errno == EINTR);
  close(exec_fds[0]);
  if (got == static_cast<ssize_t>(sizeof(exec_errno))) {
    close(pipe_fds[0]);
    while (waitpid(pid, nullptr, 0) < 0 && errno == EINTR) {
    }
    return cannot_start(exec_errno);
  }
  std::string pending;
  char buffer[65536];
  while (true) {
    const ssize_t n = read(pipe_fds[0], buffer, sizeof(buffer));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    log_file.write(buffer, n);
    pending.append(buffer, static_cast<size_t>(n));
    size_t start = 0, end;
    while ((end = pending.find('\n', start)) != std::string::npos) {
      if (on_line) on_line(pending.substr(start, end - start));
      start = end + 1;
    }
    pending.erase(0, start);
  }
  if (!pending.empty() && on_line) on_line(pending);
  close(pipe_fds[0]);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) {
      SetError(error, std::string("waitpid: ") + std::strerror(errno));
      return 127;
    }
  }
  const int code = WIFEXITED(status) ? WEXITSTATUS(status)
                                     : (WIFSIGNALED(status) ? -WTERMSIG(status) : -1);
  log_file << "\n[exit code " << code << "]\n";
  return code;
}

ColmapDriver::ColmapDriver(ColmapDriverOptions options) : options_(std::move(options)) {
  std::string error;
  if (!options_.Check(&error)) {
    throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) +
                                ": ColmapDriverOptions: " + error);
  }
}

ColmapMatcher ColmapDriver::ChooseMatcher(size_t num_images) const {
  if (options_.matcher != ColmapMatcher::kAuto) return options_.matcher;
  return num_images <= static_cast<size_t>(options_.exhaustive_max_images)
             ? ColmapMatcher::kExhaustive
             : ColmapMatcher::kSequential;
}

std::vector<std::string> ColmapDriver::FeatureExtractorArgs(const ColmapRunRequest& r) const {
  const ColmapDriverOptions& o = options_;
  std::vector<std::string> args = {o.colmap_binary,
          "feature_extractor",
          "--database_path", (r.workspace / "database.db").string(),
          "--image_path", r.image_root.string(),
          "--ImageReader.camera_model", o.camera_model,
          // One camera per trace folder (a single folder gives a single camera).
          "--ImageReader.single_camera_per_folder", Bool(o.single_camera),
          "--SiftExtraction.use_gpu", "0",
          "--SiftExtraction.num_threads", std::to_string(o.num_threads),
          "--SiftExtraction.max_num_features", std::to_string(o.max_num_features),
          "--SiftExtraction.peak_threshold", core::Num(o.peak_threshold, 17),
          "--SiftExtraction.domain_size_pooling", Bool(o.domain_size_pooling),
          "--SiftExtraction.estimate_affine_shape", Bool(o.estimate_affine_shape)};
  if (!o.camera_params.empty()) args.insert(args.end(), {"--ImageReader.camera_params", o.camera_params});
  return args;
}

std::vector<std::string> ColmapDriver::MatcherArgs(const ColmapRunRequest& r,
                                                   ColmapMatcher matcher) const {
  const ColmapDriverOptions& o = options_;
  std::vector<std::string> args = {o.colmap_binary,
                                   matcher == ColmapMatcher::kExhaustive ? "exhaustive_matcher"
                                                                         : "sequential_matcher",
                                   "--database_path", (r.workspace / "database.db").string(),
                                   "--SiftMatching.use_gpu", "0",
                                   "--SiftMatching.num_threads", std::to_string(o.num_threads)};
  if (matcher != ColmapMatcher::kExhaustive) {
    const bool loop = !o.vocab_tree_path.empty();
    args.insert(args.end(), {"--SequentialMatching.overlap", std::to_string(o.sequential_overlap),
                             "--SequentialMatching.loop_detection", Bool(loop)});
    if (loop) args.insert(args.end(), {"--SequentialMatching.vocab_tree_path", o.vocab_tree_path});
  }
  return args;
}

std::vector<std::string> ColmapDriver::MapperArgs(const ColmapRunRequest& r, bool fixed_intrinsics,
                                                   const std::filesystem::path& output) const {
  const ColmapDriverOptions& o = options_;
  std::vector<std::string> args = {
      o.colmap_binary,
      "mapper",
      "--database_path", (r.workspace / "database.db").string(),
      "--image_path", r.image_root.string(),
      "--output_path", (output.empty() ? r.workspace / "sparse" : output).string(),
      "--Mapper.num_threads", std::to_string(o.num_threads),
      "--Mapper.init_min_tri_angle", core::Num(o.init_min_tri_angle, 17),
      "--Mapper.init_min_num_inliers", std::to_string(o.init_min_num_inliers),
      "--Mapper.min_model_size", std::to_string(o.min_model_size),
      "--Mapper.multiple_models", "1"};
  if (fixed_intrinsics) {
    args.insert(args.end(), {"--Mapper.ba_refine_focal_length", "0", "--Mapper.ba_refine_extra_params", "0",
                             "--Mapper.ba_refine_principal_point", "0"});
  }
  return args;
}

std::vector<std::string> ColmapDriver::BundleAdjusterArgs(const std::filesystem::path& model) const {
  return {options_.colmap_binary,
          "bundle_adjuster",
          "--input_path", model.string(),
          "--output_path", model.string(),
          "--BundleAdjustment.refine_focal_length", "1",
          "--BundleAdjustment.refine_extra_params", "1",
          "--BundleAdjustment.refine_principal_point", "0"};
}

ColmapRunResult ColmapDriver::Run(const ColmapRunRequest& request,
                                  const ColmapProgressCallback& progress) const {
  ColmapRunResult result;
  result.database = request.workspace / "database.db";
  result.sparse_dir = request.workspace / "sparse";
  const std::filesystem::path logs = request.workspace / "logs";
  std::error_code ec;
  std::filesystem::create_directories(logs, ec);
  std::filesystem::remove(result.database, ec);
  std::filesystem::remove(request.workspace / "database.db-shm", ec);
  std::filesystem::remove(request.workspace / "database.db-wal", ec);
  std::filesystem::remove_all(result.sparse_dir, ec);
  std::filesystem::create_directories(result.sparse_dir, ec);
  if (ec) {
    result.error = request.workspace.string() + ": cannot prepare the workspace: " + ec.message();
    return result;
  }
  result.matcher_used = ChooseMatcher(request.num_images);
  const std::vector<std::string> env = {"QT_QPA_PLATFORM=offscreen"};
  auto report = [&](const std::string& stage, const std::string& message) {
    if (progress) progress(stage, message);
  };

  // Runs one stage; false (with result.error set) when it fails to start or exits non-zero.
  auto run_stage = [&](const char* stage, const std::vector<std::string>& args,
                       const std::function<void(const std::string&)>& on_line,
                       const std::string& log_name = {}) {
    ColmapStageResult s;
    s.stage = stage;
    s.command = ShellQuote(args);
    s.log = logs / ((log_name.empty() ? std::string(stage) : log_name) + ".log");
    const auto start = std::chrono::steady_clock::now();
    std::string error;
    s.exit_code = RunLoggedProcess(args, env, s.log, on_line, &error);
    s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    result.stages.push_back(s);
    if (s.exit_code != 0) {
      result.error = std::string(stage) + " failed (exit code " + std::to_string(s.exit_code) +
                     (error.empty() ? "" : ": " + error) + "); log: " + s.log.string();
      return false;
    }
    return true;
  };

  // "Processed file [12/40]" (feature_extractor), "Matching block [1/3, 2/3]" (exhaustive),
  // "Matching image [12/40]" (sequential), "Registering image #7 (8)" (mapper).
  static const std::regex kProcessed(R"(Processed file \[(\d+)/(\d+)\])");
  static const std::regex kBlock(R"(Matching block \[(\d+)/(\d+), (\d+)/(\d+)\])");
  static const std::regex kImage(R"(Matching image \[(\d+)/(\d+)\])");
  static const std::regex kRegister(R"(Registering image #(\d+) \((\d+)\))");

  Throttle features_throttle;
  size_t processed = 0, total = request.num_images;
  if (!run_stage(kStageFeatures, FeatureExtractorArgs(request), [&](const std::string& line) {
        std::smatch m;
        if (std::regex_search(line, m, kProcessed)) {
          processed = std::stoul(m[1]);
          total = std::stoul(m[2]);
          if (features_throttle.Ready() || processed == total) {
            report(kStageFeatures, "features " + std::to_string(processed) + "/" +
                                       std::to_string(total) + " images");
          }
        }
      })) {
    return result;
  }
  result.num_features_images = processed;

  Throttle matcher_throttle;
  if (!run_stage(kStageMatching, MatcherArgs(request, result.matcher_used),
                 [&](const std::string& line) {
                   std::smatch m;
                   if (std::regex_search(line, m, kBlock) && matcher_throttle.Ready()) {
                     report(kStageMatching, "block " + m[1].str() + "/" + m[2].str() + ", " +
                                                m[3].str() + "/" + m[4].str());
                   } else if (std::regex_search(line, m, kImage) && matcher_throttle.Ready()) {
                     report(kStageMatching, "image " + m[1].str() + "/" + m[2].str());
                   }
                 })) {
    return result;
  }

  // One mapper run into `output`; its largest model's size from the log, or nullopt when COLMAP
  // failed (result.error set).
  struct MapperRun {
    size_t registered = 0;
    bool no_initial_pair = false;
    bool any_model = false;
  };
  auto run_mapper = [&](const char* stage, bool fixed, const std::filesystem::path& output)
      -> std::optional<MapperRun> {
    MapperRun run;
    Throttle throttle;
    if (!run_stage(stage, MapperArgs(request, fixed, output), [&](const std::string& line) {
          std::smatch m;
          if (line.find("No good initial image pair found") != std::string::npos) {
            run.no_initial_pair = true;
          }
          if (std::regex_search(line, m, kRegister)) {
            // The number in parentheses is the count registered in the current sub-model, this
            // image included.
            const size_t registered = std::stoul(m[2]);
            run.registered = std::max(run.registered, registered);
            if (throttle.Ready()) {
              report(stage, "registered " + std::to_string(registered) + "/" +
                                std::to_string(request.num_images) + " images" +
                                (fixed ? " (intrinsics fixed)" : ""));
            }
          }
        })) {
      return std::nullopt;
    }
    result.stages.back().detail = "largest model " + std::to_string(run.registered) + " images" +
                                  (fixed ? " (intrinsics fixed)" : "");
    // COLMAP exits 0 even when it reconstructs nothing: look for sub-models.
    std::string list_error;
    const auto models = ColmapModelFolders(output, &list_error);
    run.any_model = models && !models->empty();
    if (!run.any_model) run.registered = 0;
    return run;
  };
  // The final adjustment, intrinsics free, of every model of a fixed-intrinsics run.
  auto adjust_models = [&](const std::filesystem::path& dir) {
    std::string list_error;
    const auto models = ColmapModelFolders(dir, &list_error);
    if (!models) {
      result.error = list_error;
      return false;
    }
    for (const auto& model : *models) {
      report(kStageBundleAdjuster, "model " + model.filename().string() + ": refining the intrinsics");
      if (!run_stage(kStageBundleAdjuster, BundleAdjusterArgs(model), nullptr,
                     std::string(kStageBundleAdjuster) + "_" + model.filename().string())) {
        return false;
      }
      result.stages.back().detail = "model " + model.filename().string() + ", intrinsics refined";
    }
    return true;
  };

  using Intrinsics = ColmapDriverOptions::Intrinsics;
  const Intrinsics mode = options_.mapper_intrinsics;
  std::optional<MapperRun> kept;
  std::string first_failure;  // kAuto: why the first run failed outright, when it did
  if (mode == Intrinsics::kFixed) {
    kept = run_mapper(kStageMapperFixed, true, result.sparse_dir);
    if (!kept) return result;
    result.intrinsics_used = IntrinsicsName(Intrinsics::kFixed);
  } else if (mode != Intrinsics::kFixedThenRefine) {
    kept = run_mapper(kStageMapper, false, result.sparse_dir);
    if (!kept) {
      // COLMAP's mapper exits 1 when its last attempt finds no initial pair, even after it
      // registered part of the images (a corridor walk, nondeterministically): in kAuto the
      // fixed-intrinsics run is the retry, as for a small model.
      if (mode != Intrinsics::kAuto) return result;
      first_failure = result.error;
      result.error.clear();
    } else {
      result.intrinsics_used = IntrinsicsName(Intrinsics::kRefine);
    }
  }
  const bool retry = mode == Intrinsics::kAuto &&
                     (!kept || static_cast<double>(kept->registered) <
                                   options_.retry_below_fraction * static_cast<double>(request.num_images));
  if (mode == Intrinsics::kFixedThenRefine || retry) {
    if (!first_failure.empty()) {
      report(kStageMapperFixed, "the first mapper run failed (" + first_failure + "); mapping again with the intrinsics fixed");
    } else if (retry) {
      report(kStageMapperFixed, "the largest model holds " + std::to_string(kept->registered) + "/" +
                                    std::to_string(request.num_images) +
                                    " images; mapping again with the intrinsics fixed");
    }
    const std::filesystem::path fixed_dir = request.workspace / "sparse_fixed";
    std::filesystem::remove_all(fixed_dir, ec);
    std::filesystem::create_directories(fixed_dir, ec);
    if (ec) {
      result.error = fixed_dir.string() + ": cannot create: " + ec.message();
      return result;
    }
    const auto fixed = run_mapper(kStageMapperFixed, true, fixed_dir);
    if (!fixed) {
      if (!first_failure.empty()) result.error = first_failure + "; then " + result.error;
      return result;
    }
    if (!kept || fixed->registered > kept->registered) {
      if (fixed->any_model && !adjust_models(fixed_dir)) return result;
      std::filesystem::remove_all(result.sparse_dir, ec);
      std::filesystem::rename(fixed_dir, result.sparse_dir, ec);
      if (ec) {
        result.error = result.sparse_dir.string() + ": cannot replace with " + fixed_dir.string() + ": " +
                       ec.message();
        return result;
      }
      kept = fixed;
      result.intrinsics_used = IntrinsicsName(Intrinsics::kFixedThenRefine);
    } else {
      report(kStageMapperFixed, "kept the first run: " + std::to_string(kept->registered) + " vs " +
                                    std::to_string(fixed->registered) + " images");
      std::filesystem::remove_all(fixed_dir, ec);
    }
  }
  result.max_registered_images = kept->registered;
  result.no_initial_pair = kept->no_initial_pair;

  if (!kept->any_model) {
    const std::string log = result.stages.back().log.string();
    result.error =
        std::string("mapper: no model reconstructed from ") + std::to_string(request.num_images) +
        " images (" +
        (result.no_initial_pair
             ? "COLMAP found no good initial image pair; try a lower --init-min-tri-angle, "
               "--init-min-num-inliers or --peak-threshold, or more overlapping images"
             : "at most " + std::to_string(result.max_registered_images) +
                   " images registered, below the minimum model size") +
        "); log: " + log;
    return result;
  }
  result.ok = true;
  return result;
}

}  // namespace emloc::mapping
