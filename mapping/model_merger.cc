#include "emloc/mapping/model_merger.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <stdexcept>
#include <utility>

#include <Eigen/Geometry>
#include <Eigen/SVD>

namespace emloc::mapping {

namespace {

bool Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

// Least-squares similarity on the pairs selected by `use` (Umeyama 1991's closed form on
// weighted centroids and covariance): minimises sum_i w_i |s R x_i + t - y_i|^2 with
// w_i = 1 / radius_i^2, or w_i = 1 without radii.
std::optional<core::Sim3d> Umeyama(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
                                   const std::vector<double>* radius, const std::vector<size_t>& use) {
  const auto weight = [&](size_t i) { return radius ? 1.0 / ((*radius)[i] * (*radius)[i]) : 1.0; };
  double wsum = 0.0;
  Eigen::Vector3d mx = Eigen::Vector3d::Zero(), my = Eigen::Vector3d::Zero();
  for (size_t i : use) {
    const double w = weight(i);
    wsum += w;
    mx += w * source[i];
    my += w * target[i];
  }
  if (!(wsum > 0.0)) return std::nullopt;
  mx /= wsum;
  my /= wsum;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  double var_x = 0.0;
  for (size_t i : use) {
    const double w = weight(i) / wsum;
    const Eigen::Vector3d dx = source[i] - mx, dy = target[i] - my;
    cov += w * dy * dx.transpose();
    var_x += w * dx.squaredNorm();
  }
  if (!(var_x > 0.0)) return std::nullopt;
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Vector3d d = Eigen::Vector3d::Ones();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0.0) d.z() = -1.0;
  const Eigen::Matrix3d r = svd.matrixU() * d.asDiagonal() * svd.matrixV().transpose();
  const double scale = svd.singularValues().dot(d) / var_x;
  if (!(scale > 0.0) || !std::isfinite(scale) || !r.allFinite()) return std::nullopt;
  return core::Sim3d(scale, Eigen::Quaterniond(r).normalized(), my - scale * r * mx);
}

// Three points spanning a triangle (not near a line), relative to their size.
bool NonDegenerate(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector3d u = b - a, v = c - a;
  const double scale = std::max({u.squaredNorm(), v.squaredNorm(), (c - b).squaredNorm()});
  return scale > 0.0 && u.cross(v).squaredNorm() > 1e-6 * scale * scale;
}

// Distance of a point from the nearest camera observing it (0 when none is in the model): its
// triangulation error grows with it.
double PointDepth(const ColmapModel& model, const ColmapPoint3D& point) {
  double best = 0.0;
  for (const ColmapTrackElement& e : point.track) {
    const auto image = model.images.find(e.image_id);
    if (image == model.images.end()) continue;
    const double d = (point.xyz - image->second.world_from_camera.translation).norm();
    if (best == 0.0 || d < best) best = d;
  }
  return best;
}

// The triangulated point of keypoint `idx` of `image`, or nullopt; false with *error when the
// index exceeds the image's keypoints in the model.
bool PointOf(const ColmapImage& image, uint32_t idx, std::optional<uint64_t>* point, std::string* error) {
  if (idx >= image.points2d.size()) {
    return Fail(error, "database match index " + std::to_string(idx) + " exceeds the " +
                           std::to_string(image.points2d.size()) + " keypoints of image " + image.name +
                           " in the model");
  }
  const uint64_t id = image.points2d[idx].point3d_id;
  *point = id == kColmapInvalidPoint3dId ? std::nullopt : std::optional<uint64_t>(id);
  return true;
}

}  // namespace

bool ModelMergeOptions::Check(std::string* error) const {
  if (!(inlier_radius_fraction > 0.0) || !std::isfinite(inlier_radius_fraction)) {
    return Fail(error, "inlier_radius_fraction must be positive and finite");
  }
  if (min_inliers < 3) return Fail(error, "min_inliers must be >= 3");
  if (!(min_inlier_ratio >= 0.0 && min_inlier_ratio <= 1.0)) return Fail(error, "min_inlier_ratio must be in [0, 1]");
  if (ransac_iterations < 1) return Fail(error, "ransac_iterations must be >= 1");
  return true;
}

std::optional<std::vector<PointLink>> FindPointLinks(const ColmapModel& source, const ColmapModel& target,
                                                     const ColmapDatabase& database, std::string* error) {
  const auto in = [](const ColmapModel& m, uint32_t id) { return m.images.count(id) > 0; };
  const auto matches = database.ReadVerifiedMatches(
      [&](uint32_t a, uint32_t b) { return (in(source, a) && in(target, b)) || (in(target, a) && in(source, b)); },
      error);
  if (!matches) return std::nullopt;
  std::set<std::pair<uint64_t, uint64_t>> links;
  for (const ColmapVerifiedMatches& m : *matches) {
    // Orient the pair as (source image, target image); an image in both models may serve as
    // either, so try both orientations.
    for (int flip = 0; flip < 2; ++flip) {
      const uint32_t s_id = flip ? m.image_id2 : m.image_id1;
      const uint32_t t_id = flip ? m.image_id1 : m.image_id2;
      if (!in(source, s_id) || !in(target, t_id)) continue;
      const ColmapImage& s_image = source.images.at(s_id);
      const ColmapImage& t_image = target.images.at(t_id);
      for (const auto& [i1, i2] : m.point2d_idx) {
        std::optional<uint64_t> sp, tp;
        if (!PointOf(s_image, flip ? i2 : i1, &sp, error) || !PointOf(t_image, flip ? i1 : i2, &tp, error)) {
          return std::nullopt;
        }
        if (sp && tp) links.emplace(*sp, *tp);
      }
    }
  }
  // An image in both models: its own keypoints observe a point of each.
  for (const auto& [id, s_image] : source.images) {
    const auto t = target.images.find(id);
    if (t == target.images.end()) continue;
    const size_t n = std::min(s_image.points2d.size(), t->second.points2d.size());
    for (size_t k = 0; k < n; ++k) {
      const uint64_t sp = s_image.points2d[k].point3d_id, tp = t->second.points2d[k].point3d_id;
      if (sp != kColmapInvalidPoint3dId && tp != kColmapInvalidPoint3dId) links.emplace(sp, tp);
    }
  }
  std::vector<PointLink> out;
  out.reserve(links.size());
  for (const auto& [sp, tp] : links) {
    if (!source.points3d.count(sp) || !target.points3d.count(tp)) continue;  // dangling reference
    out.push_back({sp, tp});
  }
  return out;
}

std::optional<SimilarityFit> FitSimilarityRansac(const std::vector<Eigen::Vector3d>& source,
                                                 const std::vector<Eigen::Vector3d>& target,
                                                 const std::vector<double>& inlier_radius, int iterations,
                                                 uint32_t seed) {
  if (source.size() != target.size() || inlier_radius.size() != source.size()) {
    throw std::invalid_argument("FitSimilarityRansac: size mismatch");
  }
  for (size_t i = 0; i < source.size(); ++i) {
    if (!source[i].allFinite() || !target[i].allFinite()) {
      throw std::invalid_argument("FitSimilarityRansac: non-finite point");
    }
    if (!(inlier_radius[i] > 0.0) || !std::isfinite(inlier_radius[i])) {
      throw std::invalid_argument("FitSimilarityRansac: inlier radius must be positive and finite");
    }
  }
  const size_t n = source.size();
  if (n < 3) return std::nullopt;
  auto inliers_of = [&](const core::Sim3d& t, std::vector<size_t>* out) {
    out->clear();
    for (size_t i = 0; i < n; ++i) {
      if ((t * source[i] - target[i]).squaredNorm() < inlier_radius[i] * inlier_radius[i]) out->push_back(i);
    }
  };
  std::mt19937 rng(seed);
  std::uniform_int_distribution<size_t> pick(0, n - 1);
  std::vector<size_t> best, current;
  for (int it = 0; it < iterations; ++it) {
    const size_t a = pick(rng), b = pick(rng), c = pick(rng);
    if (a == b || b == c || a == c) continue;
    if (!NonDegenerate(source[a], source[b], source[c]) || !NonDegenerate(target[a], target[b], target[c])) continue;
    const auto t = Umeyama(source, target, nullptr, {a, b, c});
    if (!t) continue;
    inliers_of(*t, &current);
    if (current.size() > best.size()) best.swap(current);
  }
  if (best.size() < 3) return std::nullopt;
  // Refit on the inliers until the set stops growing (at most 5 times it grows); `fit` is always
  // the fit of the final `best`.
  std::optional<core::Sim3d> fit;
  for (int round = 0;; ++round) {
    fit = Umeyama(source, target, &inlier_radius, best);
    if (!fit) return std::nullopt;
    if (round == 5) break;
    inliers_of(*fit, &current);
    if (current.size() <= best.size()) break;
    best.swap(current);
  }
  SimilarityFit out;
  out.target_from_source = *fit;
  out.inliers.assign(n, false);
  double sum2 = 0.0;
  for (size_t i : best) {
    out.inliers[i] = true;
    sum2 += (*fit * source[i] - target[i]).squaredNorm();
  }
  out.num_inliers = best.size();
  out.rms_inlier_error = std::sqrt(sum2 / static_cast<double>(best.size()));
  return out;
}

void AppendModel(const ColmapModel& source, const core::Sim3d& target_from_source, ColmapModel* target,
                 const std::vector<PointLink>& fuse) {
  for (const auto& [id, camera] : source.cameras) target->cameras.emplace(id, camera);
  std::set<uint32_t> dropped;  // source images the target already holds
  for (const auto& [id, image] : source.images) {
    if (target->images.count(id)) dropped.insert(id);
  }
  // One target point per fused source point and vice versa (the first link wins).
  std::map<uint64_t, uint64_t> fused;
  std::set<uint64_t> fused_targets;
  for (const PointLink& l : fuse) {
    if (!source.points3d.count(l.source_point3d_id) || !target->points3d.count(l.target_point3d_id)) continue;
    if (fused.count(l.source_point3d_id) || fused_targets.count(l.target_point3d_id)) continue;
    fused[l.source_point3d_id] = l.target_point3d_id;
    fused_targets.insert(l.target_point3d_id);
  }
  // Observations of fused points that joined a target track (an image observes a point once).
  std::set<std::pair<uint32_t, uint32_t>> joined;
  uint64_t next_id = target->points3d.empty() ? 1 : target->points3d.rbegin()->first + 1;
  std::map<uint64_t, uint64_t> new_id;
  for (const auto& [id, point] : source.points3d) {
    if (const auto f = fused.find(id); f != fused.end()) {
      ColmapPoint3D& into = target->points3d.at(f->second);
      std::set<uint32_t> seen;
      for (const ColmapTrackElement& e : into.track) seen.insert(e.image_id);
      for (const ColmapTrackElement& e : point.track) {
        if (dropped.count(e.image_id) || !seen.insert(e.image_id).second) continue;
        into.track.push_back(e);
        joined.emplace(e.image_id, e.point2d_idx);
      }
      continue;
    }
    ColmapPoint3D moved = point;
    moved.track.clear();
    for (const ColmapTrackElement& e : point.track) {
      if (!dropped.count(e.image_id)) moved.track.push_back(e);
    }
    if (moved.track.size() < 2) continue;
    moved.point3d_id = next_id++;
    moved.xyz = target_from_source * point.xyz;
    new_id[id] = moved.point3d_id;
    target->points3d.emplace(moved.point3d_id, std::move(moved));
  }
  for (const auto& [id, image] : source.images) {
    if (dropped.count(id)) continue;
    ColmapImage moved = image;
    moved.world_from_camera.rotation = (target_from_source.rotation * image.world_from_camera.rotation).normalized();
    moved.world_from_camera.translation = target_from_source * image.world_from_camera.translation;
    moved.cam_from_world = moved.world_from_camera.Inverse();
    for (size_t k = 0; k < moved.points2d.size(); ++k) {
      ColmapPoint2D& p = moved.points2d[k];
      if (p.point3d_id == kColmapInvalidPoint3dId) continue;
      if (const auto f = fused.find(p.point3d_id); f != fused.end()) {
        p.point3d_id = joined.count({id, static_cast<uint32_t>(k)}) ? f->second : kColmapInvalidPoint3dId;
        continue;
      }
      const auto it = new_id.find(p.point3d_id);
      p.point3d_id = it == new_id.end() ? kColmapInvalidPoint3dId : it->second;
    }
    target->images.emplace(id, std::move(moved));
  }
  target->name += "+" + source.name;
}

std::optional<ModelMergeResult> MergeColmapModels(std::vector<ColmapModel> models, const ColmapDatabase& database,
                                                  const ModelMergeOptions& options, std::string* error,
                                                  const std::function<void(const std::string&)>& progress) {
  if (!options.Check(error)) return std::nullopt;
  ModelMergeResult result;
  if (models.empty()) return result;
  std::stable_sort(models.begin(), models.end(),
                   [](const ColmapModel& a, const ColmapModel& b) { return a.images.size() > b.images.size(); });
  ColmapModel merged = std::move(models.front());
  std::vector<ColmapModel> remaining(std::make_move_iterator(models.begin() + 1), std::make_move_iterator(models.end()));
  struct Attempt {
    size_t index = 0;
    size_t links = 0;
    std::optional<SimilarityFit> fit;
    std::vector<PointLink> used;  // the links fitted, in fit->inliers' order
    double radius = 0.0;
  };
  auto say = [&](const std::string& line) {
    if (progress) progress(line);
  };
  std::vector<Attempt> last;
  while (!remaining.empty()) {
    last.clear();
    for (size_t i = 0; i < remaining.size(); ++i) {
      Attempt a;
      a.index = i;
      const auto links = FindPointLinks(remaining[i], merged, database, error);
      if (!links) return std::nullopt;
      a.links = links->size();
      std::vector<Eigen::Vector3d> src, dst;
      std::vector<double> radius;
      for (const PointLink& l : *links) {
        const ColmapPoint3D& t = merged.points3d.at(l.target_point3d_id);
        const double depth = PointDepth(merged, t);
        if (!(depth > 0.0)) continue;
        src.push_back(remaining[i].points3d.at(l.source_point3d_id).xyz);
        dst.push_back(t.xyz);
        a.used.push_back(l);
        radius.push_back(options.inlier_radius_fraction * depth);
      }
      if (src.size() >= 3) {
        a.fit = FitSimilarityRansac(src, dst, radius, options.ransac_iterations, options.seed);
        std::vector<double> sorted = radius;
        std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(sorted.size() / 2), sorted.end());
        a.radius = sorted[sorted.size() / 2];
      }
      last.push_back(std::move(a));
    }
    const auto accepted = [&](const Attempt& a) {
      return a.fit && a.fit->num_inliers >= options.min_inliers &&
             static_cast<double>(a.fit->num_inliers) >= options.min_inlier_ratio * static_cast<double>(a.links);
    };
    const Attempt* best = nullptr;
    for (const Attempt& a : last) {
      if (accepted(a) && (!best || a.fit->num_inliers > best->fit->num_inliers)) best = &a;
    }
    if (!best) break;
    ColmapModel& source = remaining[best->index];
    ModelMergeStep step;
    step.source = source.name;
    step.target = merged.name;
    step.source_images = source.images.size();
    step.links = best->links;
    step.inliers = best->fit->num_inliers;
    step.scale = best->fit->target_from_source.scale;
    step.rms_inlier_error = best->fit->rms_inlier_error;
    step.inlier_radius = best->radius;
    std::ostringstream line;
    line << step.source << " (" << step.source_images << " images) into " << step.target << ": " << step.inliers
         << "/" << step.links << " links agree (median radius " << step.inlier_radius << "), scale " << step.scale
         << ", rms " << step.rms_inlier_error;
    std::vector<PointLink> fuse;
    if (options.fuse_points) {
      for (size_t k = 0; k < best->used.size(); ++k) {
        if (best->fit->inliers[k]) fuse.push_back(best->used[k]);
      }
    }
    const size_t points_before = merged.points3d.size() + source.points3d.size();
    AppendModel(source, best->fit->target_from_source, &merged, fuse);
    step.fused_points = points_before - merged.points3d.size();  // fused, or dropped (short tracks)
    line << "; " << step.fused_points << " points fused or dropped";
    say(line.str());
    result.merges.push_back(step);
    remaining.erase(remaining.begin() + static_cast<long>(best->index));
  }
  for (const Attempt& a : last) {
    if (a.index >= remaining.size()) continue;
    const std::string note = remaining[a.index].name + ": " + std::to_string(a.links) + " links, " +
                             std::to_string(a.fit ? a.fit->num_inliers : 0) + " agree";
    result.unmerged.push_back(note);
    say(note + "; kept as a separate model");
  }
  result.models.push_back(std::move(merged));
  for (ColmapModel& m : remaining) result.models.push_back(std::move(m));
  return result;
}

std::optional<ColmapModel> BundleAdjustModel(const ColmapModel& model, const ColmapDriver& driver,
                                             const std::filesystem::path& dir, const std::filesystem::path& log,
                                             std::string* error) {
  if (!WriteColmapModel(model, dir, error)) return std::nullopt;
  std::string run_error;
  const int code = RunLoggedProcess(driver.BundleAdjusterArgs(dir), {"QT_QPA_PLATFORM=offscreen"}, log, nullptr,
                                    &run_error);
  if (code != 0) {
    Fail(error, "bundle_adjuster failed (exit code " + std::to_string(code) + (run_error.empty() ? "" : ": " + run_error) +
                    "); log: " + log.string());
    return std::nullopt;
  }
  auto adjusted = ReadColmapModel(dir, error);
  if (!adjusted) return std::nullopt;
  adjusted->name = model.name;
  return adjusted;
}

}  // namespace emloc::mapping
