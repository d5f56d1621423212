#include "mapping/camera_checks.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <unordered_map>
#include <utility>

#include "components/core/format.h"

namespace emloc::mapping {
namespace {

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

std::string Folder(const std::string& name) {
  const size_t slash = name.rfind('/');
  return slash == std::string::npos ? std::string() : name.substr(0, slash);
}

std::string Leaf(const std::string& name) {
  const size_t slash = name.rfind('/');
  return slash == std::string::npos ? name : name.substr(slash + 1);
}

double Median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  const double upper = values[mid];
  if (values.size() % 2 == 1) return upper;
  return 0.5 * (upper + *std::max_element(values.begin(), values.begin() + mid));
}

// What the checks found for one camera, before a primary reason is chosen.
struct Findings {
  std::string chain_jump, too_few, behind;  // detail per failed check, "" when passed
};

// The chain-jump check on one chain (image ids in name order); writes a detail per displaced
// camera into `findings`.
void CheckChain(const ColmapModel& model, const std::vector<uint32_t>& chain,
                const CameraCheckOptions& options, std::map<uint32_t, Findings>* findings) {
  const size_t n = chain.size();
  std::vector<Eigen::Vector3d> centre(n);
  for (size_t i = 0; i < n; ++i) centre[i] = model.images.at(chain[i]).world_from_camera.translation;
  std::vector<double> steps;
  for (size_t i = 1; i < n; ++i) steps.push_back((centre[i] - centre[i - 1]).norm());
  const double median_step = Median(steps);
  if (!(median_step > 0.0)) return;
  const double limit = options.jump_factor * median_step;
  auto name = [&](size_t i) { return Leaf(model.images.at(chain[i]).name); };

  for (size_t run = 1; run <= static_cast<size_t>(options.max_run); ++run) {
    // Two anchors plus the run.
    if (n < run + 2) break;
    for (size_t first = 0; first + run <= n; ++first) {
      const size_t last = first + run - 1;  // inclusive
      size_t a = 0, b = 0;
      if (first > 0 && last + 1 < n) {
        a = first - 1;
        b = last + 1;
      } else if (first == 0) {
        a = last + 1;
        b = last + 2;
      } else {
        a = first - 1;
        b = first - 2;  // first >= 2 since n >= run + 2 and last == n - 1
      }
      if (b >= n) continue;
      if ((centre[a] - centre[b]).norm() > limit) continue;
      bool displaced = true;
      for (size_t i = first; i <= last && displaced; ++i) {
        displaced = (centre[i] - centre[a]).norm() > limit && (centre[i] - centre[b]).norm() > limit;
      }
      if (!displaced) continue;
      for (size_t i = first; i <= last; ++i) {
        std::string& detail = (*findings)[chain[i]].chain_jump;
        if (!detail.empty()) continue;
        detail = "chain jump: " + core::Num((centre[i] - centre[a]).norm(), 3) + " and " +
                 core::Num((centre[i] - centre[b]).norm(), 3) + " from " + name(a) + " and " +
                 name(b) + " (median step " + core::Num(median_step, 3) + ", limit " +
                 core::Num(options.jump_factor, 3) + " x = " + core::Num(limit, 3) +
                 (run > 1 ? "; one of " + std::to_string(run) + " consecutive displaced cameras"
                          : std::string()) +
                 (first == 0 || last + 1 == n ? "; end of the chain" : "") + ")";
      }
    }
  }
}

}  // namespace

bool CameraCheckOptions::Check(std::string* error) const {
  if (!std::isfinite(jump_factor) || !(jump_factor > 1.0)) {
    return SetError(error, "camera checks: jump_factor must be > 1");
  }
  if (max_run < 1 || !(max_run + 1 < jump_factor)) {
    return SetError(error, "camera checks: max_run must be >= 1 and max_run + 1 < jump_factor "
                           "(the anchors of a run are max_run + 1 frames apart)");
  }
  if (min_observations < 0) return SetError(error, "camera checks: min_observations must be >= 0");
  if (!(max_behind_fraction >= 0.0 && max_behind_fraction < 1.0)) {
    return SetError(error, "camera checks: max_behind_fraction must be in [0, 1)");
  }
  return true;
}

std::string CameraDropReasonName(CameraDropReason reason) {
  switch (reason) {
    case CameraDropReason::kChainJump:
      return "chain jump";
    case CameraDropReason::kTooFewObservations:
      return "too few observations";
    case CameraDropReason::kPointsBehind:
      return "points behind the camera";
  }
  return "unknown";
}

CameraCheckResult CheckCameras(const std::vector<ColmapModel>& models,
                               const CameraCheckOptions& options) {
  CameraCheckResult result;
  for (size_t k = 0; k < models.size(); ++k) {
    const ColmapModel& model = models[k];
    result.checked += model.images.size();
    std::map<uint32_t, Findings> findings;

    if (options.check_chain) {
      // Chains: one per trace folder, in name order (the graph builder's frame order).
      std::map<std::string, std::vector<std::pair<std::string, uint32_t>>> chains;
      for (const auto& [id, image] : model.images) {
        chains[Folder(image.name)].emplace_back(image.name, id);
      }
      for (auto& [folder, named] : chains) {
        std::sort(named.begin(), named.end());
        std::vector<uint32_t> chain;
        for (const auto& entry : named) chain.push_back(entry.second);
        if (chain.size() >= 3) ++result.chains;
        CheckChain(model, chain, options, &findings);
      }
    }

    for (const auto& [id, image] : model.images) {
      std::set<uint64_t> observed;
      for (const ColmapPoint2D& p : image.points2d) {
        if (p.point3d_id != kColmapInvalidPoint3dId) observed.insert(p.point3d_id);
      }
      if (options.check_observations &&
          observed.size() < static_cast<size_t>(options.min_observations)) {
        findings[id].too_few = "too few observations: " + std::to_string(observed.size()) +
                               " registered 3D points observed (minimum " +
                               std::to_string(options.min_observations) + ")";
      }
      if (options.check_points_behind && !observed.empty()) {
        size_t behind = 0;
        for (uint64_t point_id : observed) {
          const auto point = model.points3d.find(point_id);
          if (point == model.points3d.end()) continue;
          if (!((image.cam_from_world * point->second.xyz).z() > 0.0)) ++behind;
        }
        const double share = static_cast<double>(behind) / static_cast<double>(observed.size());
        if (share > options.max_behind_fraction) {
          findings[id].behind = "points behind the camera: " + std::to_string(behind) + " of " +
                                std::to_string(observed.size()) + " observed points (" +
                                core::Num(100.0 * share, 3) + " %, limit " +
                                core::Num(100.0 * options.max_behind_fraction, 3) +
                                " %) have depth <= 0";
        }
      }
    }

    std::vector<DroppedCamera> dropped;
    for (const auto& [id, f] : findings) {
      std::vector<std::pair<CameraDropReason, std::string>> failed;
      if (!f.chain_jump.empty()) failed.emplace_back(CameraDropReason::kChainJump, f.chain_jump);
      if (!f.too_few.empty()) failed.emplace_back(CameraDropReason::kTooFewObservations, f.too_few);
      if (!f.behind.empty()) failed.emplace_back(CameraDropReason::kPointsBehind, f.behind);
      if (failed.empty()) continue;
      DroppedCamera d;
      d.model_index = k;
      d.image_id = id;
      d.image_name = model.images.at(id).name;
      d.reason = failed.front().first;
      d.detail = failed.front().second;
      for (size_t i = 1; i < failed.size(); ++i) d.detail += "; also " + failed[i].second;
      switch (d.reason) {
        case CameraDropReason::kChainJump:
          ++result.chain_jumps;
          break;
        case CameraDropReason::kTooFewObservations:
          ++result.too_few_observations;
          break;
        case CameraDropReason::kPointsBehind:
          ++result.points_behind;
          break;
      }
      dropped.push_back(std::move(d));
    }
    std::sort(dropped.begin(), dropped.end(), [](const DroppedCamera& a, const DroppedCamera& b) {
      return a.image_name < b.image_name;
    });
    for (DroppedCamera& d : dropped) result.dropped.push_back(std::move(d));
  }
  return result;
}

std::string CameraCheckSummary(const CameraCheckResult& result) {
  const size_t dropped = result.dropped.size();
  std::string out = std::to_string(result.checked - dropped) + "/" + std::to_string(result.checked) +
                    " kept, " + std::to_string(dropped) + " dropped";
  std::vector<std::string> parts;
  if (result.chain_jumps) parts.push_back(std::to_string(result.chain_jumps) + " chain jump");
  if (result.too_few_observations) {
    parts.push_back(std::to_string(result.too_few_observations) + " too few observations");
  }
  if (result.points_behind) parts.push_back(std::to_string(result.points_behind) + " points behind");
  for (size_t i = 0; i < parts.size(); ++i) out += (i ? ", " : ": ") + parts[i];
  return out;
}

std::vector<size_t> DropCameras(const std::vector<DroppedCamera>& dropped,
                                std::vector<ColmapModel>* models) {
  std::vector<std::set<uint32_t>> drop(models->size());
  for (const DroppedCamera& d : dropped) {
    if (d.model_index < models->size()) drop[d.model_index].insert(d.image_id);
  }
  for (size_t k = 0; k < models->size(); ++k) {
    if (drop[k].empty()) continue;
    ColmapModel& model = (*models)[k];
    for (uint32_t id : drop[k]) model.images.erase(id);
    // Tracks lose the dropped images; points left with one view go, and the kept images'
    // references to them are cleared.
    std::vector<std::pair<uint32_t, uint32_t>> orphaned;  // (image id, point2D index)
    for (auto it = model.points3d.begin(); it != model.points3d.end();) {
      auto& track = it->second.track;
      track.erase(std::remove_if(track.begin(), track.end(),
                                 [&](const ColmapTrackElement& e) {
                                   return drop[k].count(e.image_id) > 0;
                                 }),
                  track.end());
      if (track.size() >= 2) {
        ++it;
        continue;
      }
      for (const ColmapTrackElement& e : track) orphaned.emplace_back(e.image_id, e.point2d_idx);
      it = model.points3d.erase(it);
    }
    for (const auto& [image_id, index] : orphaned) {
      auto image = model.images.find(image_id);
      if (image != model.images.end() && index < image->second.points2d.size()) {
        image->second.points2d[index].point3d_id = kColmapInvalidPoint3dId;
      }
    }
  }
  std::vector<size_t> removed;
  for (size_t k = models->size(); k-- > 0;) {
    if ((*models)[k].images.empty()) {
      models->erase(models->begin() + static_cast<std::ptrdiff_t>(k));
      removed.push_back(k);
    }
  }
  std::reverse(removed.begin(), removed.end());
  return removed;
}

}  // namespace emloc::mapping
