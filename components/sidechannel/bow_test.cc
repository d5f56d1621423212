// Bag of visual words and the FAB-MAP-style likelihood: k-means determinism and recovery of
// separated clusters, assignment, the vocabulary file, input validation, the likelihood on
// synthetic places, the normalisation, batch vs one by one; and a run on the real corridor frames.

#include "emloc/sidechannel/bow.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/matcher/features.h"
#include "emloc/matcher/image_input.h"
#include "tests/testing/test_env.h"

namespace emloc::sidechannel {
namespace {

namespace fs = std::filesystem;

// `per_cluster` points around each of `clusters` centres spaced ~100 apart (noise sigma 1).
BowDescriptors Clustered(int clusters, int per_cluster, std::mt19937& rng, BowDescriptors* truth) {
  std::normal_distribution<float> noise(0.0f, 1.0f);
  std::uniform_real_distribution<float> coord(0.0f, 255.0f);
  truth->resize(clusters, kSiftDimension);
  for (int c = 0; c < clusters; ++c) {
    for (int d = 0; d < kSiftDimension; ++d) (*truth)(c, d) = coord(rng);
  }
  BowDescriptors x(clusters * per_cluster, kSiftDimension);
  for (int i = 0; i < x.rows(); ++i) {
    for (int d = 0; d < kSiftDimension; ++d) x(i, d) = (*truth)(i % clusters, d) + noise(rng);
  }
  return x;
}

Vocabulary TrainOrDie(const BowDescriptors& x, int k, uint64_t seed = 7) {
  VocabularyOptions options;
  options.num_words = k;
  options.seed = seed;
  std::string error;
  auto v = Vocabulary::Train(x, options, nullptr, &error);
  EXPECT_TRUE(v.has_value()) << error;
  return v ? *v : Vocabulary(BowDescriptors::Zero(1, kSiftDimension));
}

TEST(BowTest, KmeansIsDeterministicAndFindsSeparatedClusters) {
  std::mt19937 rng(testing::kRandomSeed);
  BowDescriptors truth;
  const BowDescriptors x = Clustered(16, 40, rng, &truth);
  VocabularyStats stats;
  VocabularyOptions options;
  options.num_words = 16;
  std::string error;
  const auto a = Vocabulary::Train(x, options, &stats, &error);
  const auto b = Vocabulary::Train(x, options, nullptr, &error);
  ASSERT_TRUE(a && b) << error;
  EXPECT_EQ(a->centres(), b->centres());
  EXPECT_EQ(stats.descriptors_used, 640u);
  EXPECT_LE(stats.iterations, options.max_iterations);
  // Every true centre has a learned centre within the noise (mean of 40 points: ~0.16 per dim).
  for (int c = 0; c < truth.rows(); ++c) {
    const double nearest = (a->centres().rowwise() - truth.row(c)).rowwise().norm().minCoeff();
    EXPECT_LT(nearest, 4.0) << "cluster " << c;
  }
  // Mean squared distance ~ 128 (noise variance 1 per dimension).
  EXPECT_NEAR(stats.mean_squared_distance, 128.0, 15.0);
  // Another seed still finds the clusters (possibly in another order).
  options.seed = 99;
  const auto c = Vocabulary::Train(x, options, nullptr, &error);
  ASSERT_TRUE(c);
  std::set<int> labels;
  for (int w : c->Assign(truth)) labels.insert(w);
  EXPECT_EQ(labels.size(), 16u);
}

TEST(BowTest, AssignmentIsTheNearestCentre) {
  std::mt19937 rng(testing::kRandomSeed);
  std::uniform_real_distribution<float> coord(0.0f, 255.0f);
  BowDescriptors centres(32, kSiftDimension), queries(200, kSiftDimension);
  for (int i = 0; i < centres.size(); ++i) centres.data()[i] = coord(rng);
  for (int i = 0; i < queries.size(); ++i) queries.data()[i] = coord(rng);
  const Vocabulary v(centres);
  const std::vector<int> words = v.Assign(queries);
  ASSERT_EQ(words.size(), 200u);
  for (int q = 0; q < queries.rows(); ++q) {
    Eigen::Index best;
    (centres.rowwise() - queries.row(q)).rowwise().squaredNorm().minCoeff(&best);
    EXPECT_EQ(words[q], best) << q;
  }
  // A centre itself maps to its own word.
  EXPECT_EQ(v.Assign(centres.middleRows(5, 1))[0], 5);
}

TEST(BowTest, NonFiniteAndWrongSizeInput) {
  std::mt19937 rng(testing::kRandomSeed);
  BowDescriptors truth;
  BowDescriptors x = Clustered(4, 10, rng, &truth);
  x(3, 17) = std::numeric_limits<float>::quiet_NaN();
  x(7, 0) = std::numeric_limits<float>::infinity();
  VocabularyOptions options;
  options.num_words = 4;
  VocabularyStats stats;
  std::string error;
  const auto v = Vocabulary::Train(x, options, &stats, &error);
  ASSERT_TRUE(v) << error;
  EXPECT_EQ(stats.descriptors_skipped, 2u);
  EXPECT_EQ(stats.descriptors_used, 38u);
  const std::vector<int> words = v->Assign(x);
  EXPECT_EQ(words[3], -1);
  EXPECT_EQ(words[7], -1);
  EXPECT_GE(words[0], 0);
  const auto h = MakeBowHistogram(*v, x, &error);
  ASSERT_TRUE(h);
  EXPECT_EQ(h->skipped, 2u);
  uint32_t total = 0;
  for (uint32_t c : h->counts) total += c;
  EXPECT_EQ(total, 38u);

  const BowDescriptors wrong = BowDescriptors::Zero(10, 64);
  EXPECT_FALSE(Vocabulary::Train(wrong, options, nullptr, &error));
  EXPECT_NE(error.find("64 columns"), std::string::npos) << error;
  EXPECT_FALSE(MakeBowHistogram(*v, wrong, &error));
  EXPECT_THROW(v->Assign(wrong), std::invalid_argument);
  // Too few finite rows for the word count, and an empty image.
  options.num_words = 39;
  EXPECT_FALSE(Vocabulary::Train(x, options, nullptr, &error));
  EXPECT_NE(error.find("38 finite descriptors"), std::string::npos) << error;
  const auto empty = MakeBowHistogram(*v, BowDescriptors(0, kSiftDimension), &error);
  ASSERT_TRUE(empty);
  EXPECT_TRUE(empty->Empty());
  options.num_words = 0;
  EXPECT_FALSE(Vocabulary::Train(x, options, nullptr, &error));
  EXPECT_THROW(Vocabulary(BowDescriptors::Zero(3, 10)), std::invalid_argument);
}

TEST(BowTest, VocabularyFileRoundTripAndCorruption) {
  std::mt19937 rng(testing::kRandomSeed);
  std::uniform_real_distribution<float> coord(-10.0f, 300.0f);
  BowDescriptors centres(9, kSiftDimension);
  for (int i = 0; i < centres.size(); ++i) centres.data()[i] = coord(rng);
  const Vocabulary v(centres);
  testing::TempDir tmp;
  const fs::path path = tmp.path() / "vocab.bin";
  std::string error;
  ASSERT_TRUE(v.Save(path, &error)) << error;
  EXPECT_FALSE(fs::exists(path.string() + ".tmp"));
  const auto loaded = Vocabulary::Load(path, &error);
  ASSERT_TRUE(loaded) << error;
  EXPECT_EQ(loaded->centres(), centres);  // bit for bit

  const std::string bytes = v.Serialize();
  auto parse = [&](const std::string& b) {
    std::istringstream in(b);
    error.clear();
    return Vocabulary::Parse(in, &error);
  };
  EXPECT_FALSE(parse(""));
  EXPECT_NE(error.find("truncated"), std::string::npos) << error;
  EXPECT_FALSE(parse(bytes.substr(0, bytes.size() - 5)));
  EXPECT_NE(error.find("truncated"), std::string::npos) << error;
  EXPECT_FALSE(parse(bytes + "x"));
  EXPECT_NE(error.find("trailing"), std::string::npos) << error;
  std::string flipped = bytes;
  flipped[100] ^= 0x40;
  EXPECT_FALSE(parse(flipped));
  EXPECT_NE(error.find("checksum"), std::string::npos) << error;
  std::string magic = bytes;
  magic[0] = 'X';
  EXPECT_FALSE(parse(magic));
  EXPECT_NE(error.find("magic"), std::string::npos) << error;
  // A word count above 65,536 is rejected before anything is allocated.
  std::string huge = bytes;
  huge[16] = huge[17] = huge[18] = huge[19] = '\xff';
  EXPECT_FALSE(parse(huge));
  EXPECT_NE(error.find("word count"), std::string::npos) << error;
  std::string dim = bytes;
  dim[12] = 64;
  EXPECT_FALSE(parse(dim));
  EXPECT_NE(error.find("dimension"), std::string::npos) << error;
  EXPECT_FALSE(Vocabulary::Load(tmp.path() / "absent.bin", &error));
  EXPECT_NE(error.find("cannot open"), std::string::npos) << error;
}

// Synthetic places: each place has a set of ~40 of 256 words; an image of a place shows each of
// its words with probability 0.7 plus ~4 random other words.
struct SyntheticPlaces {
  static constexpr int kWords = 256;
  std::vector<std::vector<uint32_t>> place_words;
  std::mt19937 rng{testing::kRandomSeed};

  explicit SyntheticPlaces(int places) {
    std::uniform_int_distribution<uint32_t> word(0, kWords - 1);
    for (int p = 0; p < places; ++p) {
      std::set<uint32_t> s;
      while (s.size() < 40) s.insert(word(rng));
      place_words.emplace_back(s.begin(), s.end());
    }
  }
  BowHistogram Image(int place) {
    std::bernoulli_distribution keep(0.7);
    std::uniform_int_distribution<uint32_t> word(0, kWords - 1);
    std::set<uint32_t> s;
    for (uint32_t w : place_words[place]) {
      if (keep(rng)) s.insert(w);
    }
    for (int j = 0; j < 4; ++j) s.insert(word(rng));
    BowHistogram h;
    h.words.assign(s.begin(), s.end());
    h.counts.assign(h.words.size(), 1);
    return h;
  }
};

TEST(BowTest, LikelihoodRanksTheTruePlaceFirst) {
  SyntheticPlaces world(60);
  std::vector<std::vector<BowHistogram>> nodes;
  for (int p = 0; p < 60; ++p) nodes.push_back({world.Image(p), world.Image(p)});
  const FabMapIndex index(SyntheticPlaces::kWords, nodes, FabMapOptions{});
  int first = 0;
  for (int p = 0; p < 60; ++p) {
    std::vector<double> ll;
    double new_ll;
    index.Score(world.Image(p), &ll, &new_ll);
    const size_t best = std::max_element(ll.begin(), ll.end()) - ll.begin();
    first += best == static_cast<size_t>(p);
    EXPECT_GT(ll[p], new_ll) << "a revisited place beats the average place";
  }
  EXPECT_GE(first, 57);
  // The likelihood drops as the query's words move away from the node's.
  BowHistogram same;
  same.words = nodes[0][0].words;
  same.counts.assign(same.words.size(), 1);
  std::vector<double> previous_ll;
  double previous = std::numeric_limits<double>::infinity();
  for (int replaced = 0; replaced <= 30; replaced += 10) {
    BowHistogram q;
    std::set<uint32_t> s(same.words.begin() + std::min<size_t>(replaced, same.words.size()), same.words.end());
    for (int j = 0; j < replaced; ++j) s.insert(static_cast<uint32_t>((7 * j + 3) % SyntheticPlaces::kWords));
    q.words.assign(s.begin(), s.end());
    q.counts.assign(q.words.size(), 1);
    const double ll0 = index.ScoreOne(q, 0);
    EXPECT_LT(ll0, previous) << replaced;
    previous = ll0;
  }
}

TEST(BowTest, NormalisationAndBatchEqualsOneByOne) {
  SyntheticPlaces world(40);
  std::vector<std::vector<BowHistogram>> nodes;
  for (int p = 0; p < 40; ++p) {
    std::vector<BowHistogram> images;
    for (int j = 0; j < p % 4; ++j) images.push_back(world.Image(p));  // 0..3 images, node 0 none
    nodes.push_back(images);
  }
  FabMapOptions options;
  const FabMapIndex index(SyntheticPlaces::kWords, nodes, options);
  for (int p = 0; p < 40; p += 3) {
    const BowHistogram q = world.Image(p);
    std::vector<double> ll;
    double new_ll;
    index.Score(q, &ll, &new_ll);
    ASSERT_EQ(ll.size(), 40u);
    for (size_t i = 0; i < ll.size(); ++i) EXPECT_NEAR(ll[i], index.ScoreOne(q, i), 1e-9 * std::abs(ll[i]) + 1e-9);
    // A node without images scores like the mean-field new place.
    EXPECT_NEAR(ll[0], new_ll, 1e-9 * std::abs(new_ll));
    std::vector<double> posterior;
    const double p_new = index.Posterior(q, &posterior);
    double sum = 0.0;
    for (double v : posterior) {
      EXPECT_GE(v, 0.0);
      sum += v;
    }
    EXPECT_GT(p_new, 0.0);
    EXPECT_LE(sum, 1.0 + 1e-12);
    EXPECT_NEAR(sum + p_new, 1.0, 1e-12);
  }
  // Without the new-place term the node posteriors sum to one; huge log-likelihoods do not overflow.
  options.new_place_probability = 0.0;
  std::vector<double> posterior;
  EXPECT_EQ(NormaliseFabMap({-5000.0, -5001.0, -9000.0}, 0.0, options, &posterior), 0.0);
  EXPECT_NEAR(posterior[0] + posterior[1] + posterior[2], 1.0, 1e-12);
  EXPECT_GT(posterior[0], posterior[1]);
  // An empty query carries no information: the prior.
  std::vector<double> ll;
  double new_ll = 1.0;
  index.Score(BowHistogram{}, &ll, &new_ll);
  EXPECT_EQ(new_ll, 0.0);
  for (double v : ll) EXPECT_EQ(v, 0.0);
  // Word ids outside the vocabulary and bad options are broken preconditions.
  BowHistogram bad;
  bad.words = {SyntheticPlaces::kWords};
  bad.counts = {1};
  EXPECT_THROW(index.Score(bad, &ll, &new_ll), std::invalid_argument);
  BowHistogram ragged;
  ragged.words = {1, 2};
  ragged.counts = {1};
  EXPECT_THROW(index.Score(ragged, &ll, &new_ll), std::invalid_argument);
  FabMapOptions wrong;
  std::string error;
  wrong.false_positive_probability = 0.9;
  EXPECT_THROW(NormaliseFabMap({0.0}, 0.0, wrong, &posterior), std::invalid_argument);
  EXPECT_FALSE(wrong.Check(&error));
  EXPECT_THROW(FabMapIndex(SyntheticPlaces::kWords, nodes, wrong), std::invalid_argument);
}

// Real corridor frames (an ordered walk): 25 map frames 8, 16, .., 200 (one image per node), a
// 128-word vocabulary from 7 of them, and 13 queries one frame after every other map frame. A hit
// is a best node within 8 frames of the query (its own map frame or the next one). Downscaled to
// 480 px, 300 features, about 2-3 s. Measured: 11 of 13 hits; chance is about 2 of 25 (8 %).
TEST(BowTest, RealCorridorQueriesFindTemporalNeighbours) {
  EMLOC_REQUIRE_SHARED_DATA("corridor/floor1");
  const fs::path dir = testing::SharedDataDir() / "corridor/floor1";
  matcher::FeatureExtractorOptions features;
  features.max_image_size = 480;
  features.max_num_features = 300;
  auto descriptors = [&](int frame) {
    char name[32];
    std::snprintf(name, sizeof(name), "frame%05d.jpg", frame);
    std::string error;
    const auto gray = matcher::LoadQueryImage(dir / name, {}, &error);
    EXPECT_TRUE(gray) << error;
    if (!gray) return BowDescriptors(0, kSiftDimension);
    const matcher::QueryFeatures f = matcher::ExtractFeatures(*gray, features);
    if (f.descriptors.empty()) return BowDescriptors(0, kSiftDimension);
    return DescriptorsFromBytes(f.descriptors.ptr<uint8_t>(), f.descriptors.rows, f.descriptors.cols);
  };
  std::vector<int> map_frames;
  for (int f = 8; f <= 200; f += 8) map_frames.push_back(f);
  std::vector<BowDescriptors> map_descriptors;
  for (int f : map_frames) map_descriptors.push_back(descriptors(f));
  BowDescriptors training(0, kSiftDimension);
  for (size_t i = 0; i < map_descriptors.size(); i += 4) {
    BowDescriptors grown(training.rows() + map_descriptors[i].rows(), kSiftDimension);
    grown << training, map_descriptors[i];
    training = grown;
  }
  const Vocabulary vocabulary = TrainOrDie(training, 128);
  std::vector<std::vector<BowHistogram>> nodes;
  std::string error;
  for (const auto& d : map_descriptors) nodes.push_back({*MakeBowHistogram(vocabulary, d, &error)});
  const FabMapIndex index(vocabulary.NumWords(), nodes, FabMapOptions{});
  int hits = 0, queries = 0;
  for (size_t i = 0; i < map_frames.size(); i += 2) {
    const int query_frame = map_frames[i] + 1;
    const auto h = MakeBowHistogram(vocabulary, descriptors(query_frame), &error);
    ASSERT_TRUE(h) << error;
    std::vector<double> ll;
    double new_ll;
    index.Score(*h, &ll, &new_ll);
    const size_t best = std::max_element(ll.begin(), ll.end()) - ll.begin();
    hits += std::abs(map_frames[best] - query_frame) <= 8;
    ++queries;
  }
  EXPECT_GE(hits, queries * 6 / 10) << hits << " of " << queries;
}

}  // namespace
}  // namespace emloc::sidechannel
