#include "emloc/sidechannel/magnetic.h"

#include <cmath>
#include <limits>
#include <random>

#include "tests/testing/test_env.h"

namespace emloc::sidechannel {
namespace {

// O(n m) reference: full matrix, same step pattern, cells outside the same band set to +inf
// (band >= max(n, m) gives unconstrained DTW).
double ReferenceDtw(const std::vector<float>& a, const std::vector<float>& b, int band) {
  const size_t n = a.size(), m = b.size();
  const double inf = std::numeric_limits<double>::infinity();
  const double slope = n > 1 ? double(m - 1) / double(n - 1) : 0.0;
  const double w = n == m ? double(band) : std::max(double(band), 0.5 * std::max(slope, 1.0));
  std::vector<std::vector<double>> D(n, std::vector<double>(m, inf));
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = 0; j < m; ++j) {
      const bool in_band = n == 1 || std::fabs(double(j) - double(i) * slope) <= w + 1e-9;
      if (!in_band) continue;
      const double d = std::fabs(double(a[i]) - b[j]);
      if (i == 0 && j == 0) {
        D[i][j] = 2 * d;
        continue;
      }
      double best = inf;
      if (i > 0) best = std::min(best, D[i - 1][j] + d);
      if (j > 0) best = std::min(best, D[i][j - 1] + d);
      if (i > 0 && j > 0) best = std::min(best, D[i - 1][j - 1] + 2 * d);
      D[i][j] = best;
    }
  }
  return D[n - 1][m - 1] / double(n + m);
}

std::vector<float> Random(std::mt19937& rng, size_t n) {
  std::normal_distribution<float> g(0.0f, 5.0f);
  std::vector<float> v(n);
  for (float& x : v) x = g(rng);
  return v;
}

TEST(MagneticTest, BandedDtwEqualsBruteForceReference) {
  std::mt19937 rng(testing::kRandomSeed);
  std::uniform_int_distribution<int> len(1, 30);
  for (int trial = 0; trial < 300; ++trial) {
    const auto a = Random(rng, len(rng));
    const auto b = Random(rng, len(rng));
    for (int band : {0, 1, 3, 100}) {
      ASSERT_NEAR(BandedDtw(a, b, band), ReferenceDtw(a, b, band), 1e-9)
          << "n=" << a.size() << " m=" << b.size() << " band=" << band;
    }
  }
}

TEST(MagneticTest, BandedDtwManyEqualsOneByOne) {
  // Mostly query-length segments (the eight-lane path), some shorter / longer / empty ones, and
  // a count that leaves a partial group.
  std::mt19937 rng(testing::kRandomSeed);
  for (size_t n : {size_t{1}, size_t{5}, size_t{21}, size_t{128}, size_t{129}}) {
    const auto a = Random(rng, n);
    std::vector<std::vector<float>> segments;
    for (int i = 0; i < 23; ++i) {
      const size_t m = i % 5 == 4 ? static_cast<size_t>(i % 3 == 0 ? 0 : n / 2 + 1) : n;
      segments.push_back(Random(rng, m));
    }
    std::vector<const float*> b;
    std::vector<size_t> m;
    for (const auto& seg : segments) {
      b.push_back(seg.data());
      m.push_back(seg.size());
    }
    for (int band : {0, 1, 3, 200}) {
      std::vector<double> out(segments.size(), -1.0);
      BandedDtwMany(a.data(), a.size(), b.data(), m.data(), b.size(), band, out.data());
      for (size_t i = 0; i < segments.size(); ++i) {
        const double one = BandedDtw(a, segments[i], band);
        // Bit for bit, +inf included.
        EXPECT_TRUE(out[i] == one) << "n=" << n << " segment " << i << " band " << band << ": " << out[i] << " vs " << one;
      }
    }
  }
  EXPECT_THROW(BandedDtwMany(nullptr, 0, nullptr, nullptr, 0, -1, nullptr), std::invalid_argument);
}

TEST(MagneticTest, BandBehaviour) {
  std::mt19937 rng(testing::kRandomSeed);
  const auto a = Random(rng, 25);
  const auto b = Random(rng, 25);
  // Band 0 on equal lengths is the diagonal: the mean absolute difference.
  double mad = 0;
  for (size_t i = 0; i < a.size(); ++i) mad += std::fabs(double(a[i]) - b[i]);
  EXPECT_NEAR(BandedDtw(a, b, 0), mad / a.size(), 1e-9);
  // A wider band can only find a cheaper path; a full band is unconstrained DTW.
  double last = BandedDtw(a, b, 0);
  for (int band = 1; band <= 25; ++band) {
    const double d = BandedDtw(a, b, band);
    EXPECT_LE(d, last + 1e-12);
    last = d;
  }
  EXPECT_NEAR(BandedDtw(a, b, 25), ReferenceDtw(a, b, 1000), 1e-9);
  EXPECT_NEAR(BandedDtw(a, a, 3), 0.0, 1e-12);
  // A time-warped copy (each sample repeated) matches itself with DTW at zero cost.
  std::vector<float> stretched;
  for (float v : a) stretched.insert(stretched.end(), {v, v});
  EXPECT_NEAR(BandedDtw(a, stretched, 3), 0.0, 1e-12);
  EXPECT_GT(BandedDtw(a, b, 3), 0.5);
}

TEST(MagneticTest, BatchScoreEqualsPerNode) {
  std::mt19937 rng(testing::kRandomSeed);
  std::vector<std::vector<float>> nodes;
  for (int i = 0; i < 100; ++i) nodes.push_back(Random(rng, 10 + i % 15));
  nodes.push_back({});
  MagneticIndex index(nodes, DtwOptions{});
  const auto q = Random(rng, 21);
  std::vector<double> d;
  index.Score(q, &d);
  ASSERT_EQ(d.size(), nodes.size());
  for (size_t i = 0; i < nodes.size(); ++i) {
    if (nodes[i].empty()) {
      EXPECT_TRUE(std::isinf(d[i]));
    } else {
      EXPECT_DOUBLE_EQ(d[i], BandedDtw(q, nodes[i], DtwOptions{}.band));
    }
  }
}

TEST(MagneticTest, SegmentsOverDistanceAndMalformedInput) {
  // Straight 20 m walk in 20 s; |B| = 40 + walked metres; a NaN sample in the middle.
  std::vector<core::Waypoint> wps(2);
  wps[0].stamp_ns = 0;
  wps[1].stamp_ns = 20'000'000'000;
  wps[1].position_m = Eigen::Vector2d(20, 0);
  std::vector<core::MagneticSample> samples;
  for (int k = 0; k <= 1000; ++k) {
    core::MagneticSample s;
    s.stamp_ns = int64_t(k) * 20'000'000;
    const double d = k * 0.02;
    s.field_ut = Eigen::Vector3d(0, 0, 40 + d);
    if (k == 500) s.field_ut.x() = NAN;
    samples.push_back(s);
  }
  const MagneticTrack track = MagneticTrackOverDistance(samples, wps);
  EXPECT_EQ(track.axis.size(), 1000u);  // NaN dropped
  MagneticSegmentOptions options;
  options.subtract_mean = false;
  const auto seg = ExtractMagneticSegment(track, 15.0, options);
  ASSERT_EQ(seg.size(), 21u);  // 10 m every 0.5 m, both ends included
  EXPECT_NEAR(seg.front(), 45.0, 0.05);
  EXPECT_NEAR(seg.back(), 55.0, 0.05);
  options.subtract_mean = true;
  const auto centred = ExtractMagneticSegment(track, 15.0, options);
  EXPECT_NEAR(centred.front(), -5.0, 0.05);
  // Near the start the segment is clipped; too short -> empty.
  EXPECT_EQ(ExtractMagneticSegment(track, 4.0, options).size(), 9u);
  EXPECT_TRUE(ExtractMagneticSegment(track, 1.0, options).empty());
  EXPECT_TRUE(ExtractMagneticSegment(MagneticTrack{}, 5.0, options).empty());
  EXPECT_TRUE(MagneticTrackOverDistance({}, wps).axis.empty());
  EXPECT_TRUE(MagneticTrackOverDistance(samples, {}).axis.empty());
  EXPECT_TRUE(std::isinf(BandedDtw({}, {1.0f}, 3)));
  // All-NaN input gives an empty track, not a crash.
  for (auto& s : samples) s.field_ut.y() = NAN;
  EXPECT_TRUE(MagneticTrackOverTime(samples).axis.empty());
  MagneticSegmentOptions bad;
  bad.spacing = 0;
  std::string error;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_THROW(ExtractMagneticSegment(track, 5.0, bad), std::invalid_argument);
}

}  // namespace
}  // namespace emloc::sidechannel
