// Likelihood of one query against 10,000 nodes (issue 4: WiFi and magnetic each <= 10 ms).
// Synthetic fingerprints sized like ILC site1/F3 radio-graph nodes: ~1,000 APs on the floor,
// ~80 fresh APs per node fingerprint, magnetic segments of 21 samples (10 m every 0.5 m); image
// bags of words sized like the corridor frames in `emloc_eval bowcal` (256 words, ~95 observed
// per image, one image per node).
// Run: build/bin/emloc_sidechannel_benchmark --benchmark_repetitions=5
//        --benchmark_report_aggregates_only=true
#include <algorithm>
#include <random>

#include <benchmark/benchmark.h>

#include "emloc/sidechannel/bow.h"
#include "emloc/sidechannel/magnetic.h"
#include "emloc/sidechannel/wifi.h"

namespace emloc::sidechannel {
namespace {

constexpr uint32_t kSeed = 20261213;

WifiFingerprint RandomFingerprint(std::mt19937& rng, int num_aps, int aps_per_node) {
  std::uniform_int_distribution<int> ap(0, num_aps - 1);
  std::uniform_real_distribution<float> rssi(-95, -40);
  WifiFingerprint fp;
  for (int k = 0; k < aps_per_node; ++k) {
    fp.aps.push_back({static_cast<uint64_t>(ap(rng)), rssi(rng), 16.0f, 1});
  }
  std::sort(fp.aps.begin(), fp.aps.end(), [](auto& a, auto& b) { return a.bssid < b.bssid; });
  fp.aps.erase(std::unique(fp.aps.begin(), fp.aps.end(),
                           [](auto& a, auto& b) { return a.bssid == b.bssid; }),
               fp.aps.end());
  return fp;
}

void BM_WifiScore(benchmark::State& state) {
  const int nodes = static_cast<int>(state.range(0));
  std::mt19937 rng(kSeed);
  std::vector<WifiFingerprint> fps;
  for (int i = 0; i < nodes; ++i) fps.push_back(RandomFingerprint(rng, 1000, 80));
  const WifiIndex index(std::move(fps), WifiLikelihoodOptions{});
  const WifiFingerprint query = RandomFingerprint(rng, 1000, 80);
  std::vector<double> d;
  for (auto _ : state) {
    index.Score(query, &d);
    benchmark::DoNotOptimize(d.data());
  }
  state.SetItemsProcessed(state.iterations() * nodes);
}
BENCHMARK(BM_WifiScore)->Arg(10000)->Unit(benchmark::kMillisecond);

void BM_MagneticScore(benchmark::State& state) {
  const int nodes = static_cast<int>(state.range(0));
  const int band = static_cast<int>(state.range(1));
  std::mt19937 rng(kSeed);
  std::normal_distribution<float> g(0, 5);
  std::vector<std::vector<float>> segments(nodes, std::vector<float>(21));
  for (auto& s : segments) {
    for (float& v : s) v = g(rng);
  }
  DtwOptions options;
  options.band = band;
  const MagneticIndex index(segments, options);
  std::vector<float> query(21);
  for (float& v : query) v = g(rng);
  std::vector<double> d;
  for (auto _ : state) {
    index.Score(query, &d);
    benchmark::DoNotOptimize(d.data());
  }
  state.SetItemsProcessed(state.iterations() * nodes);
}
BENCHMARK(BM_MagneticScore)->Args({10000, 3})->Args({10000, 6})->Unit(benchmark::kMillisecond);

BowHistogram RandomBagOfWords(std::mt19937& rng, int num_words, int words_per_image) {
  std::vector<uint32_t> all(num_words);
  for (int w = 0; w < num_words; ++w) all[w] = static_cast<uint32_t>(w);
  std::shuffle(all.begin(), all.end(), rng);
  BowHistogram h;
  h.words.assign(all.begin(), all.begin() + words_per_image);
  std::sort(h.words.begin(), h.words.end());
  h.counts.assign(h.words.size(), 1);
  return h;
}

// FabMapIndex::Score (log-likelihoods only; NormaliseFabMap is one exp per node on top).
void BM_FabMapScore(benchmark::State& state) {
  const int nodes = static_cast<int>(state.range(0));
  const int num_words = static_cast<int>(state.range(1));
  std::mt19937 rng(kSeed);
  std::vector<std::vector<BowHistogram>> bags;
  for (int i = 0; i < nodes; ++i) bags.push_back({RandomBagOfWords(rng, num_words, 95)});
  const FabMapIndex index(num_words, bags, FabMapOptions{});
  const BowHistogram query = RandomBagOfWords(rng, num_words, 95);
  std::vector<double> ll;
  double new_ll = 0.0;
  for (auto _ : state) {
    index.Score(query, &ll, &new_ll);
    benchmark::DoNotOptimize(ll.data());
  }
  state.SetItemsProcessed(state.iterations() * nodes);
}
BENCHMARK(BM_FabMapScore)->Args({10000, 256})->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace emloc::sidechannel

BENCHMARK_MAIN();
