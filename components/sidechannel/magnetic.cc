#include "emloc/sidechannel/magnetic.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <stdexcept>

#include "emloc/sidechannel/floor_protocol.h"

namespace emloc::sidechannel {

bool MagneticSegmentOptions::Check(std::string* error) const {
  if (!(length > 0.0) || !std::isfinite(length)) {
    *error = "length must be positive and finite";
    return false;
  }
  if (!(spacing > 0.0) || !(spacing <= length)) {
    *error = "spacing must be positive and <= length";
    return false;
  }
  if (min_samples < 1) {
    *error = "min_samples must be >= 1";
    return false;
  }
  return true;
}

bool DtwOptions::Check(std::string* error) const {
  if (band < 0) {
    *error = "band must be >= 0";
    return false;
  }
  if (!(scale > 0.0) || !std::isfinite(scale)) {
    *error = "scale must be positive and finite";
    return false;
  }
  return true;
}

namespace {

bool FiniteSample(const core::MagneticSample& s) { return s.field_ut.allFinite(); }

}  // namespace

MagneticTrack MagneticTrackOverDistance(const std::vector<core::MagneticSample>& samples,
                                        const std::vector<core::Waypoint>& waypoints) {
  MagneticTrack track;
  if (waypoints.empty()) return track;
  // Cumulative distance at each waypoint, then a single forward sweep over the samples.
  std::vector<double> cumulative(waypoints.size(), 0.0);
  for (size_t i = 1; i < waypoints.size(); ++i) {
    if (waypoints[i].stamp_ns < waypoints[i - 1].stamp_ns) {
      throw std::invalid_argument("MagneticTrackOverDistance: waypoints not sorted");
    }
    cumulative[i] =
        cumulative[i - 1] + (waypoints[i].position_m - waypoints[i - 1].position_m).norm();
  }
  size_t w = 0;
  for (const core::MagneticSample& s : samples) {
    if (!FiniteSample(s)) continue;
    if (s.stamp_ns < waypoints.front().stamp_ns || s.stamp_ns > waypoints.back().stamp_ns) continue;
    while (w + 1 < waypoints.size() && waypoints[w + 1].stamp_ns < s.stamp_ns) ++w;
    double d = cumulative[w];
    if (w + 1 < waypoints.size() && waypoints[w + 1].stamp_ns > waypoints[w].stamp_ns) {
      const double f = static_cast<double>(s.stamp_ns - waypoints[w].stamp_ns) /
                       static_cast<double>(waypoints[w + 1].stamp_ns - waypoints[w].stamp_ns);
      d += std::clamp(f, 0.0, 1.0) * (cumulative[w + 1] - cumulative[w]);
    }
    if (!track.axis.empty() && d < track.axis.back()) continue;  // unsorted input: skip
    track.axis.push_back(d);
    track.magnitude_ut.push_back(static_cast<float>(s.field_ut.norm()));
  }
  return track;
}

MagneticTrack MagneticTrackOverTime(const std::vector<core::MagneticSample>& samples) {
  MagneticTrack track;
  for (const core::MagneticSample& s : samples) {
    if (!FiniteSample(s)) continue;
    if (track.axis.empty()) track.start_ns = s.stamp_ns;
    const double t = static_cast<double>(s.stamp_ns - track.start_ns) * 1e-9;
    if (!track.axis.empty() && t < track.axis.back()) continue;
    track.axis.push_back(t);
    track.magnitude_ut.push_back(static_cast<float>(s.field_ut.norm()));
  }
  return track;
}

std::vector<float> ExtractMagneticSegment(const MagneticTrack& track, double end_axis,
                                          const MagneticSegmentOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("MagneticSegmentOptions: " + error);
  std::vector<float> out;
  if (track.axis.empty() || !std::isfinite(end_axis)) return out;
  const auto& ax = track.axis;
  const double start = std::max(ax.front(), end_axis - options.length);
  const long steps = static_cast<long>(std::floor((end_axis - start) / options.spacing + 1e-9));
  for (long k = steps; k >= 0; --k) {
    const double c = end_axis - static_cast<double>(k) * options.spacing;
    // Average of the samples within +-spacing/2 (a box filter against sensor noise); the
    // nearest sample by axis when the window is empty (the walker was fast or the rate low).
    const auto lo = std::lower_bound(ax.begin(), ax.end(), c - 0.5 * options.spacing);
    const auto hi = std::upper_bound(ax.begin(), ax.end(), c + 0.5 * options.spacing);
    if (lo < hi) {
      double sum = 0.0;
      for (auto it = lo; it < hi; ++it) sum += track.magnitude_ut[static_cast<size_t>(it - ax.begin())];
      out.push_back(static_cast<float>(sum / static_cast<double>(hi - lo)));
    } else {
      if (c < ax.front() || c > ax.back()) continue;
      size_t i = static_cast<size_t>(lo - ax.begin());
      if (i > 0 && (i == ax.size() || c - ax[i - 1] < ax[i] - c)) --i;
      out.push_back(track.magnitude_ut[i]);
    }
  }
  if (out.size() < options.min_samples) return {};
  if (options.subtract_mean) {
    double mean = 0.0;
    for (float v : out) mean += v;
    mean /= static_cast<double>(out.size());
    for (float& v : out) v = static_cast<float>(v - mean);
  }
  return out;
}

namespace {

// Equal lengths (the common case: query and node segments resampled alike): integer row bounds
// [i - w, i + w] and two stack rows, the hot loop of the batch scorer.
double BandedDtwEqual(const float* a, const float* b, size_t n, long w) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  constexpr size_t kStack = 128;
  // Rows are stored from index 1; slot 0 is a permanent +inf, so the diagonal predecessor of
  // column 0 needs no branch.
  double stack_rows[2 * (kStack + 1)];
  std::vector<double> heap_rows;
  double* prev = stack_rows;
  double* cur = stack_rows + kStack + 1;
  if (n > kStack) {
    heap_rows.assign(2 * (n + 1), kInf);
    prev = heap_rows.data();
    cur = heap_rows.data() + n + 1;
  }
  prev[0] = kInf;
  cur[0] = kInf;
  ++prev;
  ++cur;
  const long ln = static_cast<long>(n);
  long phi = std::min(ln - 1, w);
  prev[0] = 2.0 * std::fabs(static_cast<double>(a[0]) - b[0]);
  for (long j = 1; j <= phi; ++j) prev[j] = prev[j - 1] + std::fabs(static_cast<double>(a[0]) - b[j]);
  if (phi + 1 < ln) prev[phi + 1] = kInf;
  for (long i = 1; i < ln; ++i) {
    const long lo = std::max(0L, i - w);
    const long hi = std::min(ln - 1, i + w);
    const double ai = a[i];
    // Left neighbour of the band start is outside the band: +inf.
    double left = kInf;
    for (long j = lo; j <= hi; ++j) {
      const double d = std::fabs(ai - b[j]);
      // vertical (prev[hi] is +inf when hi == i + w), diagonal, horizontal
      const double vertical = prev[j] + d;
      const double diagonal = prev[j - 1] + 2.0 * d;
      const double horizontal = left + d;
      const double m = diagonal < horizontal ? diagonal : horizontal;
      left = vertical < m ? vertical : m;
      cur[j] = left;
    }
    if (hi + 1 < ln) cur[hi + 1] = kInf;
    std::swap(prev, cur);
  }
  return prev[ln - 1] / static_cast<double>(2 * n);
}

// BandedDtwEqual for kLanes segments at once, the same operations in the same order per lane
// (so the same results). The lanes sit in kHalves GCC vectors of 4 doubles per cell: the lanes'
// independent recurrences run side by side in SIMD registers, two vectors deep (the horizontal
// term chains the cells of a row, so one vector alone waits on its own latency). On x86-64
// compiled for AVX2 and for the baseline (each vector two SSE2 registers), chosen at load time.
constexpr size_t kHalves = 2;
constexpr size_t kLanes = 4 * kHalves;
constexpr size_t kLaneStack = 128;
using Lane4 = double __attribute__((vector_size(4 * sizeof(double))));
using Mask4 = int64_t __attribute__((vector_size(4 * sizeof(double))));
// Not under TSan: the ifunc resolver GCC generates for target_clones is instrumented too and
// runs during relocation, before the TSan runtime is initialised (every executable linking
// this file crashed at load). The TSan build takes the baseline variant only.
#if defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define EMLOC_NO_TARGET_CLONES 1
#endif
#endif
#if defined(__SANITIZE_THREAD__)
#define EMLOC_NO_TARGET_CLONES 1
#endif
#if defined(__x86_64__) && defined(__GNUC__) && !defined(EMLOC_NO_TARGET_CLONES)
#define EMLOC_DTW_TARGETS __attribute__((target_clones("avx2", "default")))
#else
#define EMLOC_DTW_TARGETS
#endif

EMLOC_DTW_TARGETS
void BandedDtwEqualLanes(const float* a, const float* const* b, size_t n, long w, double* out) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const Lane4 inf = Lane4{} + kInf;
  const Mask4 no_sign = Mask4{} + std::numeric_limits<int64_t>::max();
  // |x| of every lane: the sign bits cleared (a macro, not a function: GCC's ABI for passing
  // such vectors by value differs between the two compiled variants).
#define EMLOC_LANE_ABS(x) reinterpret_cast<Lane4>(reinterpret_cast<Mask4>(x) & no_sign)
  Lane4 rows[2][kLaneStack + 1][kHalves];
  Lane4 bt[kLaneStack][kHalves];
  for (size_t j = 0; j < n; ++j) {
    double column[kLanes];
    for (size_t k = 0; k < kLanes; ++k) column[k] = b[k][j];
    std::memcpy(bt[j], column, sizeof(column));
  }
  Lane4(*prev)[kHalves] = rows[0] + 1;  // slot -1: +inf (the diagonal of column 0)
  Lane4(*cur)[kHalves] = rows[1] + 1;
  for (size_t h = 0; h < kHalves; ++h) rows[0][0][h] = rows[1][0][h] = inf;
  const long ln = static_cast<long>(n);
  const long phi = std::min(ln - 1, w);
  const double a0 = a[0];
  for (size_t h = 0; h < kHalves; ++h) prev[0][h] = 2.0 * EMLOC_LANE_ABS(a0 - bt[0][h]);
  for (long j = 1; j <= phi; ++j) {
    for (size_t h = 0; h < kHalves; ++h) prev[j][h] = prev[j - 1][h] + EMLOC_LANE_ABS(a0 - bt[j][h]);
  }
  if (phi + 1 < ln) {
    for (size_t h = 0; h < kHalves; ++h) prev[phi + 1][h] = inf;
  }
  for (long i = 1; i < ln; ++i) {
    const long lo = std::max(0L, i - w);
    const long hi = std::min(ln - 1, i + w);
    const double ai = a[i];
    Lane4 left[kHalves];
    for (size_t h = 0; h < kHalves; ++h) left[h] = inf;
    for (long j = lo; j <= hi; ++j) {
      for (size_t h = 0; h < kHalves; ++h) {
        const Lane4 d = EMLOC_LANE_ABS(ai - bt[j][h]);
        const Lane4 vertical = prev[j][h] + d;
        const Lane4 diagonal = prev[j - 1][h] + 2.0 * d;
        const Lane4 horizontal = left[h] + d;
        const Lane4 m = diagonal < horizontal ? diagonal : horizontal;
        left[h] = vertical < m ? vertical : m;
        cur[j][h] = left[h];
      }
    }
    if (hi + 1 < ln) {
      for (size_t h = 0; h < kHalves; ++h) cur[hi + 1][h] = inf;
    }
    std::swap(prev, cur);
  }
#undef EMLOC_LANE_ABS
  double last[kLanes];
  std::memcpy(last, prev[ln - 1], sizeof(last));
  for (size_t k = 0; k < kLanes; ++k) out[k] = last[k] / static_cast<double>(2 * n);
}
#undef EMLOC_DTW_TARGETS

}  // namespace

void BandedDtwMany(const float* a, size_t n, const float* const* b, const size_t* m, size_t count, int band,
                   double* out) {
  if (band < 0) throw std::invalid_argument("BandedDtwMany: band must be >= 0");
  // Equal-length segments are gathered into groups of kLanes; the rest go one by one.
  const float* group[kLanes];
  size_t group_index[kLanes];
  size_t filled = 0;
  const bool lanes = n > 0 && n <= kLaneStack;
  for (size_t i = 0; i < count; ++i) {
    if (!lanes || m[i] != n) {
      out[i] = BandedDtw(a, n, b[i], m[i], band);
      continue;
    }
    group[filled] = b[i];
    group_index[filled] = i;
    if (++filled == kLanes) {
      double r[kLanes];
      BandedDtwEqualLanes(a, group, n, band, r);
      for (size_t k = 0; k < kLanes; ++k) out[group_index[k]] = r[k];
      filled = 0;
    }
  }
  for (size_t k = 0; k < filled; ++k) out[group_index[k]] = BandedDtw(a, n, group[k], n, band);
}

double BandedDtw(const float* a, size_t n, const float* b, size_t m, int band) {
  if (band < 0) throw std::invalid_argument("BandedDtw: band must be >= 0");
  constexpr double kInf = std::numeric_limits<double>::infinity();
  if (n == 0 || m == 0) return kInf;
  if (n == m) return BandedDtwEqual(a, b, n, band);
  // Row i spans j in [c_i - w, c_i + w], c_i = i (m-1)/(n-1). For n != m the band is widened
  // to at least max(slope, 1) / 2 so every row's span is non-empty and touches the previous
  // row's (ceil(y) <= floor(y) + 1), i.e. a warping path always exists.
  const double slope = n > 1 ? static_cast<double>(m - 1) / static_cast<double>(n - 1) : 0.0;
  const double w = n == m ? static_cast<double>(band)
                          : std::max(static_cast<double>(band), 0.5 * std::max(slope, 1.0));
  auto lo_of = [&](size_t i) {
    return static_cast<long>(std::max(0.0, std::ceil(static_cast<double>(i) * slope - w - 1e-9)));
  };
  auto hi_of = [&](size_t i) {
    return static_cast<long>(std::min(static_cast<double>(m - 1),
                                      std::floor(static_cast<double>(i) * slope + w + 1e-9)));
  };
  // Row 0 of a single-row query spans everything (slope 0, band may not reach m-1).
  thread_local std::vector<double> prev, cur;
  prev.assign(m, kInf);
  cur.assign(m, kInf);
  long plo = 0, phi = n == 1 ? static_cast<long>(m - 1) : hi_of(0);
  for (long j = plo; j <= phi; ++j) {
    const double d = std::fabs(static_cast<double>(a[0]) - b[j]);
    prev[static_cast<size_t>(j)] = j == 0 ? 2.0 * d : prev[static_cast<size_t>(j - 1)] + d;
  }
  for (size_t i = 1; i < n; ++i) {
    const long lo = lo_of(i);
    const long hi = i + 1 == n ? static_cast<long>(m - 1) : hi_of(i);
    for (long j = lo; j <= hi; ++j) {
      const size_t ju = static_cast<size_t>(j);
      const double d = std::fabs(static_cast<double>(a[i]) - b[ju]);
      double best = prev[ju] + d;  // vertical
      if (j > 0) {
        best = std::min(best, prev[ju - 1] + 2.0 * d);  // diagonal
        best = std::min(best, cur[ju - 1] + d);         // horizontal
      }
      cur[ju] = best;
    }
    // Clear the previous row's band so `prev` (the next `cur`) is +inf outside its new band.
    for (long j = plo; j <= phi; ++j) prev[static_cast<size_t>(j)] = kInf;
    if (lo > 0) cur[static_cast<size_t>(lo - 1)] = kInf;
    std::swap(prev, cur);
    plo = lo;
    phi = hi;
  }
  return prev[m - 1] / static_cast<double>(n + m);
}

double MagneticLikelihood(const std::vector<float>& query, const std::vector<float>& node,
                          const DtwOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("DtwOptions: " + error);
  return std::exp(-BandedDtw(query, node, options.band) / options.scale);
}

MagneticIndex::MagneticIndex(const std::vector<std::vector<float>>& nodes,
                             const DtwOptions& options)
    : options_(options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("DtwOptions: " + error);
  offsets_.push_back(0);
  for (const auto& s : nodes) {
    values_.insert(values_.end(), s.begin(), s.end());
    offsets_.push_back(values_.size());
  }
}

void MagneticIndex::Score(const std::vector<float>& query, std::vector<double>* distances) const {
  const size_t n = NumNodes();
  distances->resize(n);
  std::vector<const float*> segments(n);
  std::vector<size_t> lengths(n);
  for (size_t i = 0; i < n; ++i) {
    segments[i] = values_.data() + offsets_[i];
    lengths[i] = offsets_[i + 1] - offsets_[i];
  }
  BandedDtwMany(query.data(), query.size(), segments.data(), lengths.data(), n, options_.band, distances->data());
}

}  // namespace emloc::sidechannel
