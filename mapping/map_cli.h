#pragma once

// The `emloc_map` command line, as a library so it is tested (COLMAP's exe/ sources):
//   emloc_map info MAP [--json]                 counts and statistics of a map file
//   emloc_map verify MAP                        full read: every CRC, entity and reference
//   emloc_map synth --nodes N --points M OUT    writes a synthetic map (demos, benchmarks)
//   emloc_map build --images DIR ... --workspace WS --out MAP   COLMAP SfM -> map (mapping_pipeline.h)
//   emloc_map densify --map IN --workspace WS --out OUT   dense depth + ray-cast visibility
//   emloc_map export MAP --ply OUT.ply          points + camera centres as ASCII PLY
//   emloc_map simulate-sidechannels --map IN --out OUT   SIMULATED WiFi / magnetic fingerprints
// Exit codes: 0 success, 1 runtime error (bad file, I/O), 2 usage error. Errors are one line on
// `err`: "emloc_map: error: <message>".

#include <ostream>
#include <string>

#include "components/core/map.h"

namespace emloc::mapping {

constexpr int kExitSuccess = 0;
constexpr int kExitRuntimeError = 1;
constexpr int kExitUsage = 2;

int RunMapCli(int argc, const char* const* argv, std::ostream& out, std::ostream& err);

// The `info --json` object: keys nodes, points, edges, traces, models, bytes,
// mean_visible_points_per_node, scale_source, plus format_version, units, cameras,
// fingerprints, scale_factor; with `metadata`, made_by (tool and version, which states the
// visibility used and, after ray-casting, the SfM-only vs ray-cast mean visible points per node).
std::string SummaryToJson(const core::MapSummary& summary,
                          const core::MapMetadata* metadata = nullptr);

}  // namespace emloc::mapping
