#include "mapping/map_cli.h"

#include <chrono>
#include <cstdio>
#include <exception>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "components/core/map_io.h"
#include "components/core/synthetic_map.h"

namespace emloc::mapping {
namespace {

constexpr char kUsage[] =
    "usage: emloc_map <command> [options]\n"
    "\n"
    "Inspect and create EM-LOC map files.\n"
    "\n"
    "commands:\n"
    "  info MAP [--json]                  print counts and statistics of a map\n"
    "  verify MAP                         read the whole map, checking every chunk and reference\n"
    "  synth --nodes N --points M OUT     write a SYNTHETIC map (demos, benchmarks, tests)\n"
    "\n"
    "Run `emloc_map <command> --help` for a command's options.\n"
    "Exit codes: 0 success, 1 runtime error, 2 usage error.\n";

constexpr char kInfoUsage[] =
    "usage: emloc_map info MAP [--json]\n"
    "\n"
    "Prints the map's format version, units, scale source and the numbers of nodes, points,\n"
    "edges, traces and models, the file size in bytes and the mean number of visible points per\n"
    "node. Reads only the header and index (fast on maps of any size); use `verify` to check\n"
    "every chunk.\n"
    "\n"
    "  --json    print one JSON object (keys nodes, points, edges, traces, models, bytes,\n"
    "            mean_visible_points_per_node, scale_source, ...)\n";

constexpr char kVerifyUsage[] =
    "usage: emloc_map verify MAP\n"
    "\n"
    "Reads the whole map into memory and checks every CRC, the index, every value and every\n"
    "reference. Prints \"ok\" and the summary, or the first problem.\n";

constexpr char kSynthUsage[] =
    "usage: emloc_map synth --nodes N --points M [--traces T] [--seed S]\n"
    "                       [--max-visible K] [--no-fingerprints] OUT\n"
    "\n"
    "Writes a SYNTHETIC map to OUT: N nodes along a simulated corridor walk, M points with\n"
    "seeded random SIFT-like descriptors, odometry edges and simulated WiFi / magnetic / BoW\n"
    "fingerprints. No real data is involved; use it for demos, benchmarks and tests.\n"
    "\n"
    "  --nodes N           number of nodes (required, >= 1)\n"
    "  --points M          number of points (required, >= 1)\n"
    "  --traces T          number of traces (default 2, at most N)\n"
    "  --seed S            random seed (default 20261213)\n"
    "  --max-visible K     cap on visible points per node (default 1000)\n"
    "  --no-fingerprints   omit the side-channel fingerprints\n";

// A usage error: printed with a hint, exit code 2.
struct UsageError {
  std::string message;
};

int Error(std::ostream& err, const std::string& message, int code) {
  // One line, whatever the message holds.
  std::string line = message;
  for (char& c : line) {
    if (c == '\n' || c == '\r') c = ' ';
  }
  err << "emloc_map: error: " << line << "\n";
  return code;
}

bool IsHelp(const std::string& arg) { return arg == "--help" || arg == "-h"; }

std::string JsonString(const std::string& s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (c < 0x20) {
          char buffer[8];
          std::snprintf(buffer, sizeof(buffer), "\\u%04x", c);
          out += buffer;
        } else {
          out += static_cast<char>(c);
        }
    }
  }
  return out + "\"";
}

std::string FormatDouble(double value) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.6g", value);
  return buffer;
}

uint64_t ParseCount(const std::string& flag, const std::string& text, uint64_t max) {
  if (text.empty() || text.find_first_not_of("0123456789") != std::string::npos) {
    throw UsageError{flag + " needs a non-negative integer, got \"" + text + "\""};
  }
  try {
    const unsigned long long value = std::stoull(text);
    if (value > max) throw UsageError{flag + " must be at most " + std::to_string(max)};
    return value;
  } catch (const std::out_of_range&) {
    throw UsageError{flag + " is out of range: " + text};
  }
}

void PrintSummary(const core::MapSummary& s, std::ostream& out) {
  out << "format version:               " << s.format_version << "\n"
      << "units:                        " << s.units << "\n"
      << "scale source:                 " << core::ScaleSourceName(s.scale_source) << " (factor "
      << FormatDouble(s.scale_factor) << ")\n"
      << "nodes:                        " << s.num_nodes << "\n"
      << "points:                       " << s.num_points << "\n"
      << "edges:                        " << s.num_edges << "\n"
      << "fingerprints:                 " << s.num_fingerprints << "\n"
      << "traces:                       " << s.num_traces << "\n"
      << "models:                       " << s.num_models << "\n"
      << "cameras:                      " << s.num_cameras << "\n"
      << "bytes:                        " << s.num_bytes << "\n"
      << "mean visible points per node: " << FormatDouble(s.mean_visible_points_per_node) << "\n";
}

int RunInfo(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  bool json = false;
  std::optional<std::string> path;
  for (const std::string& arg : args) {
    if (IsHelp(arg)) {
      out << kInfoUsage;
      return kExitSuccess;
    }
    if (arg == "--json") {
      json = true;
    } else if (!arg.empty() && arg[0] == '-') {
      throw UsageError{"info: unknown option " + arg};
    } else if (path) {
      throw UsageError{"info: more than one MAP given"};
    } else {
      path = arg;
    }
  }
  if (!path) throw UsageError{"info: missing MAP"};
  core::MapReader reader;
  std::string error;
  if (!reader.Open(*path, &error)) return Error(err, error, kExitRuntimeError);
  const core::MapSummary summary = reader.Summary();
  if (json) {
    out << SummaryToJson(summary) << "\n";
  } else {
    out << "map:                          " << *path << "\n";
    PrintSummary(summary, out);
  }
  return kExitSuccess;
}

int RunVerify(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  std::optional<std::string> path;
  for (const std::string& arg : args) {
    if (IsHelp(arg)) {
      out << kVerifyUsage;
      return kExitSuccess;
    }
    if (!arg.empty() && arg[0] == '-') throw UsageError{"verify: unknown option " + arg};
    if (path) throw UsageError{"verify: more than one MAP given"};
    path = arg;
  }
  if (!path) throw UsageError{"verify: missing MAP"};
  std::string error;
  const std::optional<core::Map> map = core::ReadMap(*path, &error);
  if (!map) return Error(err, error, kExitRuntimeError);
  core::MapSummary summary = core::Summarize(*map);
  std::error_code ec;
  summary.num_bytes = std::filesystem::file_size(*path, ec);
  out << "ok: " << *path << "\n";
  PrintSummary(summary, out);
  return kExitSuccess;
}

int RunSynth(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  core::SyntheticMapOptions options;
  std::optional<uint64_t> nodes, points;
  std::optional<std::string> path;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (IsHelp(arg)) {
      out << kSynthUsage;
      return kExitSuccess;
    }
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) throw UsageError{"synth: " + arg + " needs a value"};
      return args[++i];
    };
    if (arg == "--nodes") {
      nodes = ParseCount(arg, value(), 0xFFFFFFFEull);
    } else if (arg == "--points") {
      points = ParseCount(arg, value(), 0xFFFFFFFEull);
    } else if (arg == "--traces") {
      options.num_traces = static_cast<uint32_t>(ParseCount(arg, value(), 0xFFFFFFFEull));
    } else if (arg == "--seed") {
      options.seed = ParseCount(arg, value(), UINT64_MAX);
    } else if (arg == "--max-visible") {
      options.max_visible_points_per_node =
          static_cast<uint32_t>(ParseCount(arg, value(), 0xFFFFFFFEull));
    } else if (arg == "--no-fingerprints") {
      options.with_fingerprints = false;
    } else if (!arg.empty() && arg[0] == '-') {
      throw UsageError{"synth: unknown option " + arg};
    } else if (path) {
      throw UsageError{"synth: more than one OUT given"};
    } else {
      path = arg;
    }
  }
  if (!nodes || !points) throw UsageError{"synth: --nodes and --points are required"};
  if (!path) throw UsageError{"synth: missing OUT"};
  options.num_nodes = static_cast<uint32_t>(*nodes);
  options.num_points = static_cast<uint32_t>(*points);
  options.num_traces = std::min(options.num_traces, options.num_nodes);
  std::string error;
  if (!options.Check(&error)) throw UsageError{"synth: " + error};
  const auto start = std::chrono::steady_clock::now();
  if (!core::WriteSyntheticMap(options, *path, &error)) {
    return Error(err, error, kExitRuntimeError);
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::error_code ec;
  const uintmax_t bytes = std::filesystem::file_size(*path, ec);
  out << "wrote synthetic map " << *path << ": " << options.num_nodes << " nodes, "
      << options.num_points << " points, " << bytes << " bytes in " << FormatDouble(seconds)
      << " s\n";
  return kExitSuccess;
}

}  // namespace

std::string SummaryToJson(const core::MapSummary& s) {
  std::ostringstream json;
  json << "{\"nodes\":" << s.num_nodes << ",\"points\":" << s.num_points
       << ",\"edges\":" << s.num_edges << ",\"traces\":" << s.num_traces
       << ",\"models\":" << s.num_models << ",\"bytes\":" << s.num_bytes
       << ",\"mean_visible_points_per_node\":" << FormatDouble(s.mean_visible_points_per_node)
       << ",\"scale_source\":" << JsonString(core::ScaleSourceName(s.scale_source))
       << ",\"scale_factor\":" << FormatDouble(s.scale_factor)
       << ",\"format_version\":" << s.format_version << ",\"units\":" << JsonString(s.units)
       << ",\"cameras\":" << s.num_cameras << ",\"fingerprints\":" << s.num_fingerprints << "}";
  return json.str();
}

int RunMapCli(int argc, const char* const* argv, std::ostream& out, std::ostream& err) {
  std::vector<std::string> args;
  for (int i = 1; i < argc; ++i) args.emplace_back(argv[i]);
  try {
    if (args.empty()) return Error(err, "missing command (see emloc_map --help)", kExitUsage);
    const std::string command = args[0];
    const std::vector<std::string> rest(args.begin() + 1, args.end());
    if (IsHelp(command)) {
      out << kUsage;
      return kExitSuccess;
    }
    if (command == "info") return RunInfo(rest, out, err);
    if (command == "verify") return RunVerify(rest, out, err);
    if (command == "synth") return RunSynth(rest, out, err);
    return Error(err, "unknown command \"" + command + "\" (see emloc_map --help)", kExitUsage);
  } catch (const UsageError& e) {
    return Error(err, e.message + " (see emloc_map --help)", kExitUsage);
  } catch (const std::exception& e) {
    return Error(err, e.what(), kExitRuntimeError);
  }
}

}  // namespace emloc::mapping
