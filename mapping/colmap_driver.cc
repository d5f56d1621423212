#include "mapping/colmap_driver.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <fstream>
#include <regex>
#include <sstream>
#include <stdexcept>

extern char** environ;

namespace emloc::mapping {
namespace {

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

std::string Bool(bool b) { return b ? "1" : "0"; }

std::string Num(double v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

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

bool ColmapDriverOptions::Check(std::string* error) const {
  if (colmap_binary.empty()) return SetError(error, "colmap_binary is empty");
  if (num_threads < 1) return SetError(error, "num_threads must be >= 1");
  if (max_num_features < 100) return SetError(error, "max_num_features must be >= 100");
  if (!(peak_threshold > 0.0) || !(peak_threshold < 1.0)) {
    return SetError(error, "peak_threshold must be in (0, 1), got " + Num(peak_threshold));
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
                               Num(init_min_tri_angle));
  }
  if (init_min_num_inliers < 10) return SetError(error, "init_min_num_inliers must be >= 10");
  if (min_model_size < 2) return SetError(error, "min_model_size must be >= 2");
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

  int pipe_fds[2];
  if (pipe2(pipe_fds, O_CLOEXEC) != 0) {
    SetError(error, std::string("pipe: ") + std::strerror(errno));
    return 127;
  }
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], 1);
  posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], 2);
  pid_t pid = -1;
  const int rc = posix_spawnp(&pid, argv[0], &actions, nullptr, argv.data(), envp.data());
  posix_spawn_file_actions_destroy(&actions);
  close(pipe_fds[1]);
  if (rc != 0) {
    close(pipe_fds[0]);
    const std::string message = "cannot start " + args[0] + ": " + std::strerror(rc);
    log_file << message << "\n";
    SetError(error, message);
    return 127;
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
  return {o.colmap_binary,
          "feature_extractor",
          "--database_path", (r.workspace / "database.db").string(),
          "--image_path", r.image_root.string(),
          "--ImageReader.camera_model", o.camera_model,
          // One camera per trace folder (a single folder gives a single camera).
          "--ImageReader.single_camera_per_folder", Bool(o.single_camera),
          "--SiftExtraction.use_gpu", "0",
          "--SiftExtraction.num_threads", std::to_string(o.num_threads),
          "--SiftExtraction.max_num_features", std::to_string(o.max_num_features),
          "--SiftExtraction.peak_threshold", Num(o.peak_threshold),
          "--SiftExtraction.domain_size_pooling", Bool(o.domain_size_pooling),
          "--SiftExtraction.estimate_affine_shape", Bool(o.estimate_affine_shape)};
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

std::vector<std::string> ColmapDriver::MapperArgs(const ColmapRunRequest& r) const {
  const ColmapDriverOptions& o = options_;
  return {o.colmap_binary,
          "mapper",
          "--database_path", (r.workspace / "database.db").string(),
          "--image_path", r.image_root.string(),
          "--output_path", (r.workspace / "sparse").string(),
          "--Mapper.num_threads", std::to_string(o.num_threads),
          "--Mapper.init_min_tri_angle", Num(o.init_min_tri_angle),
          "--Mapper.init_min_num_inliers", std::to_string(o.init_min_num_inliers),
          "--Mapper.min_model_size", std::to_string(o.min_model_size),
          "--Mapper.multiple_models", "1"};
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
                       const std::function<void(const std::string&)>& on_line) {
    ColmapStageResult s;
    s.stage = stage;
    s.command = ShellQuote(args);
    s.log = logs / (std::string(stage) + ".log");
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

  Throttle mapper_throttle;
  size_t registered = 0;
  if (!run_stage(kStageMapper, MapperArgs(request), [&](const std::string& line) {
        std::smatch m;
        if (line.find("No good initial image pair found") != std::string::npos) {
          result.no_initial_pair = true;
        }
        if (std::regex_search(line, m, kRegister)) {
          // The number in parentheses is the count registered in the current sub-model, this
          // image included.
          registered = std::stoul(m[2]);
          result.max_registered_images = std::max(result.max_registered_images, registered);
          if (mapper_throttle.Ready()) {
            report(kStageMapper, "registered " + std::to_string(registered) + "/" +
                                     std::to_string(request.num_images) + " images");
          }
        }
      })) {
    return result;
  }

  // COLMAP exits 0 even when it reconstructs nothing: look for sub-models.
  bool any_model = false;
  for (std::filesystem::directory_iterator it(result.sparse_dir, ec), end; !ec && it != end;
       it.increment(ec)) {
    if (std::filesystem::exists(it->path() / "images.bin")) any_model = true;
  }
  if (!any_model) {
    const std::string log = (logs / (std::string(kStageMapper) + ".log")).string();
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
