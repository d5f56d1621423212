// emloc_eval bowcal: see eval_bowcal.h.

#include "tools/eval/eval_bowcal.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iterator>
#include <limits>
#include <numeric>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "emloc/core/statistics.h"
#include "emloc/core/time.h"
#include "emloc/matcher/features.h"
#include "emloc/matcher/image_input.h"
#include "emloc/sidechannel/bow.h"
#include "emloc/mapping/mapping_pipeline.h"
#include "tools/common/json.h"

namespace emloc::eval {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using core::Median;
using sidechannel::BowDescriptors;
using sidechannel::BowHistogram;
using sidechannel::FabMapOptions;
using tools::Json;
using tools::Real;

// The flags' ranges (CLI11 checks them; Check() too, for callers that fill the options).
struct CountRange {
  const char* flag;
  long min, max;
};
constexpr CountRange kEvery{"--every", 2, 1000};
constexpr CountRange kVocabSize{"--vocab-size", 2, 4096};
constexpr CountRange kVocabFrames{"--vocab-frames", 1, 100000};
constexpr CountRange kMaxFeatures{"--max-features", 1, 100000};
constexpr CountRange kImageSize{"--image-size", 32, 8192};
constexpr CountRange kRadius{"--radius", 0, 1000};
constexpr CountRange kMaxFrames{"--max-frames", 2, std::numeric_limits<long>::max()};

bool InRange(const CountRange& r, long value, std::string* error) {
  if (value >= r.min && value <= r.max) return true;
  *error = std::string(r.flag) + " must be in [" + std::to_string(r.min) + ", " + std::to_string(r.max) + "], got " +
           std::to_string(value);
  return false;
}

struct Scores {
  std::vector<std::vector<double>> ll;  // [query][node] log p(Z | L_i)
  std::vector<double> new_ll;           // [query] log p(Z | L_new)
};

using Truth = std::vector<std::vector<size_t>>;  // [query] true node indices

// Mean over the queries in `subset` of log sum_{true} p(L_i | Z); *new_place the mean p(new | Z).
double MeanLogTrue(const Scores& s, const Truth& truth, const std::vector<size_t>& subset,
                   const FabMapOptions& options, double* new_place = nullptr) {
  double total = 0.0, total_new = 0.0;
  std::vector<double> posterior;
  for (size_t q : subset) {
    total_new += sidechannel::NormaliseFabMap(s.ll[q], s.new_ll[q], options, &posterior);
    double p = 0.0;
    for (size_t i : truth[q]) p += posterior[i];
    total += std::log(std::max(p, 1e-300));
  }
  if (new_place != nullptr) *new_place = total_new / static_cast<double>(subset.size());
  return total / static_cast<double>(subset.size());
}

// Fraction of the queries in `subset` with a true node among the `k` best by log-likelihood
// (ties: lower index).
double HitRate(const Scores& s, const Truth& truth, const std::vector<size_t>& subset, size_t k) {
  size_t hits = 0;
  std::vector<size_t> order;
  for (size_t q : subset) {
    const std::vector<double>& ll = s.ll[q];
    order.resize(ll.size());
    std::iota(order.begin(), order.end(), 0);
    const size_t top = std::min(k, order.size());
    std::partial_sort(order.begin(), order.begin() + top, order.end(), [&](size_t a, size_t b) {
      return ll[a] > ll[b] || (ll[a] == ll[b] && a < b);
    });
    bool hit = false;
    for (size_t j = 0; j < top && !hit; ++j) {
      hit = std::find(truth[q].begin(), truth[q].end(), order[j]) != truth[q].end();
    }
    hits += hit;
  }
  return static_cast<double>(hits) / static_cast<double>(subset.size());
}

// One (pd, pf) grid point: its options and every query's log-likelihoods.
struct Candidate {
  FabMapOptions options;
  Scores scores;
};

// The candidate and temperature (log grid; T does not change the ranking) with the highest
// MeanLogTrue on `subset`: returns the candidate's index, *options with the temperature set.
size_t Fit(const std::vector<Candidate>& candidates, const Truth& truth, const std::vector<size_t>& subset,
           FabMapOptions* options, double* objective) {
  size_t best = 0;
  *objective = -std::numeric_limits<double>::infinity();
  for (size_t c = 0; c < candidates.size(); ++c) {
    FabMapOptions o = candidates[c].options;
    for (double log_t = std::log(0.5); log_t <= std::log(400.0); log_t += 0.1) {
      o.temperature = std::exp(log_t);
      const double value = MeanLogTrue(candidates[c].scores, truth, subset, o);
      if (value > *objective) {
        *objective = value;
        *options = o;
        best = c;
      }
    }
  }
  return best;
}

Scores ScoreAll(const sidechannel::FabMapIndex& index, const std::vector<BowHistogram>& queries,
                std::vector<double>* score_ms) {
  Scores s;
  s.ll.resize(queries.size());
  s.new_ll.resize(queries.size());
  for (size_t q = 0; q < queries.size(); ++q) {
    const auto t0 = Clock::now();
    index.Score(queries[q], &s.ll[q], &s.new_ll[q]);
    if (score_ms != nullptr) score_ms->push_back(core::MsSince(t0));
  }
  return s;
}

// --- load: frames and their SIFT -----------------------------------------------------------------

struct Frames {
  std::vector<std::string> names;          // name order
  std::vector<size_t> map, query;          // frame indices
  std::vector<BowDescriptors> descriptors;  // per frame (empty for unused frames)
  std::vector<double> extract_ms, descriptor_counts;  // per used frame
};

Frames LoadFrames(const BowcalEvalOptions& o, std::ostream& err) {
  Frames f;
  std::string error;
  f.names = mapping::ListImageFiles(o.images, &error);
  if (!error.empty()) throw std::runtime_error(error);
  if (o.max_frames > 0 && f.names.size() > static_cast<size_t>(o.max_frames)) f.names.resize(o.max_frames);
  for (size_t i = 0; i < f.names.size(); ++i) {
    if (i % o.every == 0) f.map.push_back(i);
    if (i % o.every == static_cast<size_t>(o.every / 2)) f.query.push_back(i);
  }
  if (f.map.size() < 2 || f.query.empty()) {
    throw std::runtime_error(o.images.string() + ": " + std::to_string(f.names.size()) +
                             " images, too few for map and query frames at --every " + std::to_string(o.every));
  }
  matcher::FeatureExtractorOptions features;
  features.max_image_size = o.image_size;
  features.max_num_features = o.max_features;
  f.descriptors.resize(f.names.size());
  err << "bowcal: SIFT on " << f.map.size() + f.query.size() << " of " << f.names.size() << " frames\n";
  std::vector<size_t> used;
  std::merge(f.map.begin(), f.map.end(), f.query.begin(), f.query.end(), std::back_inserter(used));
  for (size_t i : used) {
    const auto t0 = Clock::now();
    const auto gray = matcher::LoadQueryImage(o.images / f.names[i], {}, &error);
    if (!gray) throw std::runtime_error(f.names[i] + ": " + error);
    const matcher::QueryFeatures q = matcher::ExtractFeatures(*gray, features);
    // A frame without features (textureless) is an empty histogram: no information.
    f.descriptors[i] = q.descriptors.empty() ? BowDescriptors(0, sidechannel::kSiftDimension)
                                             : sidechannel::DescriptorsFromBytes(q.descriptors.ptr<uint8_t>(),
                                                                                 q.descriptors.rows, q.descriptors.cols);
    f.extract_ms.push_back(core::MsSince(t0));
    f.descriptor_counts.push_back(static_cast<double>(q.descriptors.rows));
  }
  return f;
}

// --- vocabulary and histograms -------------------------------------------------------------------

struct TrainedVocabulary {
  std::optional<sidechannel::Vocabulary> vocabulary;
  sidechannel::VocabularyStats stats;
  size_t frames = 0;     // map frames trained on
  double build_s = 0.0;  // k-means wall time
};

// k-means over the descriptors of vocab_frames map frames spread evenly over the walk.
TrainedVocabulary TrainVocabulary(const BowcalEvalOptions& o, const Frames& f, std::ostream& err) {
  TrainedVocabulary v;
  v.frames = std::min(f.map.size(), static_cast<size_t>(o.vocab_frames));
  std::vector<size_t> training_frames;
  Eigen::Index rows = 0;
  for (size_t j = 0; j < v.frames; ++j) {
    training_frames.push_back(f.map[j * f.map.size() / v.frames]);
    rows += f.descriptors[training_frames.back()].rows();
  }
  BowDescriptors training(rows, sidechannel::kSiftDimension);
  rows = 0;
  for (size_t i : training_frames) {
    training.middleRows(rows, f.descriptors[i].rows()) = f.descriptors[i];
    rows += f.descriptors[i].rows();
  }
  sidechannel::VocabularyOptions options;
  options.num_words = o.vocab_size;
  std::string error;
  const auto t0 = Clock::now();
  v.vocabulary = sidechannel::Vocabulary::Train(training, options, &v.stats, &error);
  if (!v.vocabulary) throw std::runtime_error("vocabulary: " + error);
  v.build_s = core::MsSince(t0) / 1000.0;
  err << "bowcal: " << o.vocab_size << " words from " << v.stats.descriptors_used << " descriptors of " << v.frames
      << " map frames, " << v.stats.iterations << " iterations, " << v.build_s << " s\n";
  if (!o.save_vocab.empty() && !v.vocabulary->Save(o.save_vocab, &error)) throw std::runtime_error(error);
  return v;
}

// Map nodes and queries as word histograms, with each query's true places.
struct Histograms {
  std::vector<std::vector<BowHistogram>> nodes;  // one histogram per map frame
  std::vector<BowHistogram> queries;
  Truth truth;
  std::vector<double> assign_ms, words_per_query;
  double chance = 0.0;  // top-1 hit rate of a uniformly random node
};

Histograms MakeHistograms(const BowcalEvalOptions& o, const Frames& f, const sidechannel::Vocabulary& vocabulary) {
  Histograms h;
  std::string error;
  for (size_t i : f.map) h.nodes.push_back({*sidechannel::MakeBowHistogram(vocabulary, f.descriptors[i], &error)});
  for (size_t i : f.query) {
    const auto t0 = Clock::now();
    h.queries.push_back(*sidechannel::MakeBowHistogram(vocabulary, f.descriptors[i], &error));
    h.assign_ms.push_back(core::MsSince(t0));
    h.words_per_query.push_back(static_cast<double>(h.queries.back().words.size()));
    h.truth.emplace_back();
    for (size_t n = 0; n < f.map.size(); ++n) {
      const long gap = static_cast<long>(f.map[n]) - static_cast<long>(i);
      if (std::labs(gap) <= o.radius) h.truth.back().push_back(n);
    }
  }
  for (const auto& t : h.truth) h.chance += static_cast<double>(t.size()) / static_cast<double>(f.map.size());
  h.chance /= static_cast<double>(h.truth.size());
  return h;
}

// --- fit -----------------------------------------------------------------------------------------

struct FitResult {
  FabMapOptions best;                  // fitted pd, pf, T
  double objective = 0.0;              // MeanLogTrue of the fit on all queries
  double new_place = 0.0;              // mean p(new | Z) under the fit
  double top1 = 0.0, top5 = 0.0;       // of the fit on all queries
  double heldout_log = 0.0, heldout_top1 = 0.0, heldout_top5 = 0.0;  // two-fold by walk halves
  double default_log = 0.0, default_top1 = 0.0, default_top5 = 0.0;  // the compiled defaults
  std::vector<double> score_ms;        // per query, with the fitted options
};

FitResult FitGrid(const Histograms& h, int num_words) {
  // Grid: pd x pf, each with every query's log-likelihoods; Fit adds the temperature.
  const FabMapOptions defaults;
  std::vector<Candidate> candidates;
  std::string error;
  for (double pd : {0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95}) {
    for (double pf : {0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.15}) {
      FabMapOptions o = defaults;
      o.detection_probability = pd;
      o.false_positive_probability = pf;
      if (!o.Check(&error)) continue;
      const sidechannel::FabMapIndex index(num_words, h.nodes, o);
      candidates.push_back({o, ScoreAll(index, h.queries, nullptr)});
    }
  }
  std::vector<size_t> all(h.queries.size()), halves[2];
  std::iota(all.begin(), all.end(), 0);
  for (size_t q : all) halves[2 * q >= h.queries.size()].push_back(q);
  FitResult r;
  const Scores& fitted_scores = candidates[Fit(candidates, h.truth, all, &r.best, &r.objective)].scores;
  MeanLogTrue(fitted_scores, h.truth, all, r.best, &r.new_place);
  r.top1 = HitRate(fitted_scores, h.truth, all, 1);
  r.top5 = HitRate(fitted_scores, h.truth, all, 5);
  // Two-fold check by walk halves: fit on one half of the queries, score the other half.
  for (int half = 0; half < 2; ++half) {
    FabMapOptions o;
    double unused = 0.0;
    const Scores& sc = candidates[Fit(candidates, h.truth, halves[half], &o, &unused)].scores;
    const std::vector<size_t>& other = halves[1 - half];
    const double weight = static_cast<double>(other.size()) / static_cast<double>(all.size());
    r.heldout_log += weight * MeanLogTrue(sc, h.truth, other, o);
    r.heldout_top1 += weight * HitRate(sc, h.truth, other, 1);
    r.heldout_top5 += weight * HitRate(sc, h.truth, other, 5);
  }
  const sidechannel::FabMapIndex fitted(num_words, h.nodes, r.best);
  ScoreAll(fitted, h.queries, &r.score_ms);
  const sidechannel::FabMapIndex compiled(num_words, h.nodes, defaults);
  const Scores default_scores = ScoreAll(compiled, h.queries, nullptr);
  r.default_log = MeanLogTrue(default_scores, h.truth, all, defaults);
  r.default_top1 = HitRate(default_scores, h.truth, all, 1);
  r.default_top5 = HitRate(default_scores, h.truth, all, 5);
  return r;
}

// --- report --------------------------------------------------------------------------------------

Json Report(const BowcalEvalOptions& o, const Frames& f, const TrainedVocabulary& v, const Histograms& h,
            const FitResult& r) {
  Json j;
  j["data"] = "real images";
  j["images"] = o.images.string();
  j["frames"] = f.names.size();
  j["map_frames"] = f.map.size();
  j["query_frames"] = f.query.size();
  j["every"] = o.every;
  j["radius_frames"] = o.radius;
  j["vocab_size"] = o.vocab_size;
  j["vocab_frames"] = v.frames;
  j["vocab_descriptors"] = v.stats.descriptors_used;
  j["vocab_iterations"] = v.stats.iterations;
  j["vocab_build_s"] = Real(v.build_s);
  j["max_features"] = o.max_features;
  j["image_size"] = o.image_size;
  j["descriptors_per_image_median"] = Real(Median(f.descriptor_counts));
  j["words_per_query_median"] = Real(Median(h.words_per_query));
  j["detection_probability"] = Real(r.best.detection_probability);
  j["false_positive_probability"] = Real(r.best.false_positive_probability);
  j["temperature"] = Real(r.best.temperature);
  j["new_place_probability"] = Real(r.best.new_place_probability);
  j["mean_log_prob_true"] = Real(r.objective);
  j["mean_new_place_posterior"] = Real(r.new_place);
  j["top1_hit_rate"] = Real(r.top1);
  j["top5_hit_rate"] = Real(r.top5);
  j["heldout_mean_log_prob_true"] = Real(r.heldout_log);
  j["heldout_top1_hit_rate"] = Real(r.heldout_top1);
  j["heldout_top5_hit_rate"] = Real(r.heldout_top5);
  j["default_mean_log_prob_true"] = Real(r.default_log);
  j["default_top1_hit_rate"] = Real(r.default_top1);
  j["default_top5_hit_rate"] = Real(r.default_top5);
  j["chance_top1_hit_rate"] = Real(h.chance);
  j["sift_ms_per_image_median"] = Real(Median(f.extract_ms));
  j["assign_ms_per_query_median"] = Real(Median(h.assign_ms));
  j["score_ms_per_query_median"] = Real(Median(r.score_ms));
  return j;
}

}  // namespace

bool BowcalEvalOptions::Check(std::string* error) const {
  return InRange(kEvery, every, error) && InRange(kVocabSize, vocab_size, error) &&
         InRange(kVocabFrames, vocab_frames, error) && InRange(kMaxFeatures, max_features, error) &&
         InRange(kImageSize, image_size, error) && InRange(kRadius, radius, error) &&
         (max_frames == 0 || InRange(kMaxFrames, max_frames, error));
}

void BindBowcalEvalOptions(CLI::App& app, BowcalEvalOptions& o) {
  auto count = [&app](const CountRange& r, auto& value, const std::string& help, const std::string& type) {
    return app.add_option(r.flag, value, help)->check(CLI::Range(r.min, r.max))->type_name(type);
  };
  app.add_option("--images", o.images, "the frames (jpg, png, ...), walking order = name order")
      ->required()
      ->type_name("DIR");
  app.add_option("--json", o.json, "where to write the results (JSON)")->required()->type_name("OUT");
  count(kEvery, o.every, "map frame stride", "N")->capture_default_str();
  count(kVocabSize, o.vocab_size, "visual words", "K")->capture_default_str();
  count(kVocabFrames, o.vocab_frames, "map frames the vocabulary is trained on, spread evenly", "M")
      ->capture_default_str();
  count(kMaxFeatures, o.max_features, "SIFT features per image at most", "F")->capture_default_str();
  count(kImageSize, o.image_size, "longer image side for SIFT", "PX")->capture_default_str();
  count(kRadius, o.radius, "ground-truth radius in frames", "R")->capture_default_str();
  count(kMaxFrames, o.max_frames, "use only the first C frames", "C");
  app.add_option("--save-vocab", o.save_vocab, "also write the vocabulary (sidechannel::Vocabulary file format)")
      ->type_name("FILE");
  app.footer(
      "Calibrates the image side channel (bag of words, FAB-MAP-style likelihood) on an ordered walk: map = "
      "frames whose index (name order) is divisible by N, queries = index N/2 mod N, true place = map frames "
      "within +-R frames. Fits pd, pf and the temperature (grid, maximum mean log-probability of the true "
      "place); reports top-1 / top-5 hit rates and time per query.");
}

int RunBowcalEval(const BowcalEvalOptions& options, std::ostream& out, std::ostream& err) {
  const Frames frames = LoadFrames(options, err);
  const TrainedVocabulary vocabulary = TrainVocabulary(options, frames, err);
  const Histograms histograms = MakeHistograms(options, frames, *vocabulary.vocabulary);
  const FitResult fit = FitGrid(histograms, vocabulary.vocabulary->NumWords());
  err << "bowcal: pd " << fit.best.detection_probability << ", pf " << fit.best.false_positive_probability << ", T "
      << fit.best.temperature << ", top-1 " << fit.top1 << "\n";
  const Json report = Report(options, frames, vocabulary, histograms, fit);
  std::string error;
  if (!tools::WriteJsonFile(options.json, report, &error)) throw std::runtime_error(error);
  err << "bowcal: wrote " << options.json.string() << "\n";
  out << tools::Dump(report);
  return 0;
}

}  // namespace emloc::eval
