#pragma once

// Geomagnetic fingerprints and their likelihood (Clark et al., Sec. "Measurement": the magnetic
// likelihood is proportional to exp(-DTW) between the query's recent magnitude sequence and the
// node's). The magnitude |B| (microtesla) is used because it does not depend on how the phone is
// held; the sequence is resampled over walked distance (or time) so walking speed matters less,
// and dynamic time warping absorbs what remains.
//
// DTW: Sakoe & Chiba (1978), symmetric step pattern (diagonal steps weigh 2, horizontal and
// vertical 1), so every warping path has total weight n + m and the accumulated cost divided by
// n + m is a per-sample average ("normalised by path length"), comparable across lengths. The
// Sakoe-Chiba band |j - i (m-1)/(n-1)| <= w makes it O(n w).

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "emloc/core/sensor_trace.h"

namespace emloc::sidechannel {

// Magnitudes along a monotone axis: walked metres or seconds since the first sample.
struct MagneticTrack {
  std::vector<double> axis;          // non-decreasing
  std::vector<float> magnitude_ut;   // |B|, microtesla, finite
  int64_t start_ns = 0;              // stamp of axis 0 for a time track
};

// Samples within the waypoints' time span, axis = walked distance along the waypoint polyline
// (the surveyor's walk; stands in for PDR distance). Non-finite samples are dropped. Samples
// must be sorted by stamp (the ILC reader keeps file order, which is time order).
MagneticTrack MagneticTrackOverDistance(const std::vector<core::MagneticSample>& samples,
                                        const std::vector<core::Waypoint>& waypoints);

// Axis = seconds since the first finite sample (no ground truth needed).
MagneticTrack MagneticTrackOverTime(const std::vector<core::MagneticSample>& samples);

struct MagneticSegmentOptions {
  double length = 10.0;  // segment length in axis units (m, or s for a time track)
  double spacing = 0.5;  // resampling step in axis units; each sample averages +-spacing/2
  size_t min_samples = 6;  // shorter segments (e.g. at a walk's start) are returned empty
  // Subtract the segment's mean: phones differ by a few uT of uncalibrated offset, so the
  // shape of the sequence transfers between devices better than its level.
  bool subtract_mean = true;
  bool Check(std::string* error) const;
};

// The segment [end_axis - length, end_axis] resampled every `spacing` (clipped at the track's
// start). Empty when fewer than min_samples resampled points have data.
std::vector<float> ExtractMagneticSegment(const MagneticTrack& track, double end_axis,
                                          const MagneticSegmentOptions& options);

struct DtwOptions {
  int band = 3;  // Sakoe-Chiba half-width in samples (widened to max(slope,1)/2 when n != m)
  double scale = 1.0;  // likelihood = exp(-dtw / scale); calibrated in tools/eval/eval_ranking.h
  bool Check(std::string* error) const;
};

// Banded, length-normalised DTW with cost |a_i - b_j| (uT). +inf when either is empty.
double BandedDtw(const float* a, size_t n, const float* b, size_t m, int band);
inline double BandedDtw(const std::vector<float>& a, const std::vector<float>& b, int band) {
  return BandedDtw(a.data(), a.size(), b.data(), b.size(), band);
}

// out[i] = BandedDtw(a, n, b[i], m[i], band) for i < count, bit for bit. Segments as long as the
// query are done four at a time (four independent dependency chains in one pass over the
// band), the others one by one: the batch form for scoring many nodes.
void BandedDtwMany(const float* a, size_t n, const float* const* b, const size_t* m, size_t count, int band,
                   double* out);

// exp(-BandedDtw / scale).
double MagneticLikelihood(const std::vector<float>& query, const std::vector<float>& node,
                          const DtwOptions& options);

// Batch scorer: the nodes' segments stored contiguously, one banded DTW each.
class MagneticIndex {
 public:
  MagneticIndex(const std::vector<std::vector<float>>& nodes, const DtwOptions& options);
  size_t NumNodes() const { return offsets_.size() - 1; }
  // distances->at(i) = BandedDtw(query, nodes[i], band).
  void Score(const std::vector<float>& query, std::vector<double>* distances) const;

 private:
  DtwOptions options_;
  std::vector<float> values_;
  std::vector<size_t> offsets_;  // node i is values_[offsets_[i], offsets_[i+1])
};

}  // namespace emloc::sidechannel
