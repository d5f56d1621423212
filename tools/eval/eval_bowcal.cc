// emloc_eval bowcal: calibrates the image side channel's FAB-MAP-style likelihood
// (components/sidechannel/bow.h) on an ordered image sequence (a walk).
//
//   emloc_eval bowcal --images DIR --json OUT [--every N] [--vocab-size K] [--vocab-frames M]
//                     [--max-features F] [--image-size PX] [--radius R] [--max-frames C]
//                     [--save-vocab FILE]
//
// Frames are the images of DIR sorted by name; frame index = position in that order. Map frames
// are the indices divisible by N (one node each), queries the indices = N/2 mod N (for N = 2 the
// odd frames, halfway between two map frames). Ground truth is index proximity: a query's true
// place is every map frame within +-R frames. The vocabulary is k-means over the SIFT
// descriptors of M map frames spread evenly over the walk (matcher::ExtractFeatures: OpenCV SIFT
// in COLMAP's RootSIFT byte convention). The fit: a grid over pd x pf x T maximising the mean
// over queries of log sum_{i true} p(L_i | Z) (the normalised likelihood's log-probability of the
// true place, new-place prior fixed at the FabMapOptions default: every query is a revisit, so
// fitting p_new would only drive it to 0). Reports the fitted values, top-1 / top-5 hit rates
// (a true place among the first 1 / 5 nodes by likelihood) for the fit and for the compiled
// defaults, a two-fold check (fit on one half of the walk's queries, score the other half),
// chance, and the time per query (word assignment, scoring; SIFT separately).

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iterator>
#include <limits>
#include <numeric>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "tools/eval/eval_cli.h"
#include "tools/eval/eval_util.h"
#include "components/matcher/features.h"
#include "components/matcher/image_input.h"
#include "components/sidechannel/bow.h"
#include "mapping/mapping_pipeline.h"

namespace emloc::eval {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using sidechannel::BowDescriptors;
using sidechannel::BowHistogram;
using sidechannel::FabMapOptions;

constexpr const char* kUsage =
    "usage: emloc_eval bowcal --images DIR --json OUT [--every N] [--vocab-size K] [--vocab-frames M]\n"
    "                         [--max-features F] [--image-size PX] [--radius R] [--max-frames C]\n"
    "                         [--save-vocab FILE]\n"
    "  Calibrates the image side channel (bag of words, FAB-MAP-style likelihood) on an ordered\n"
    "  walk: map = frames whose index (name order) is divisible by N, queries = index N/2 mod N,\n"
    "  true place = map frames within +-R frames. Fits pd, pf and the temperature (grid, maximum\n"
    "  mean log-probability of the true place); reports top-1 / top-5 hit rates and time per query.\n"
    "  --images DIR       the frames (jpg, png, ...), walking order = name order\n"
    "  --json OUT         where to write the results (JSON)\n"
    "  --every N          map frame stride (default 2)\n"
    "  --vocab-size K     visual words (default 256)\n"
    "  --vocab-frames M   map frames the vocabulary is trained on, spread evenly (default 25)\n"
    "  --max-features F   SIFT features per image at most (default 500)\n"
    "  --image-size PX    longer image side for SIFT (default 480)\n"
    "  --radius R         ground-truth radius in frames (default 2)\n"
    "  --max-frames C     use only the first C frames\n"
    "  --save-vocab FILE  also write the vocabulary (sidechannel::Vocabulary file format)\n";

int Usage(std::ostream& err, const std::string& what) { return eval::UsageError(err, "bowcal", what); }

int Fail(std::ostream& err, const std::string& what) {
  err << "emloc_eval: error: bowcal: " << what << "\n";
  return 1;
}

struct Settings {
  fs::path images, json, save_vocab;
  long every = 2, vocab_size = 256, vocab_frames = 25, max_features = 500, image_size = 480, radius = 2;
  long max_frames = -1;
};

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
    if (score_ms != nullptr) score_ms->push_back(Ms(t0, Clock::now()));
  }
  return s;
}

bool ParseArgs(const EvalArgs& args, Settings* s, std::ostream& out, std::ostream& err, int* rc) {
  struct CountOption {
    const char* name;
    long* value;
    long min, max;
  };
  const CountOption counts[] = {
      {"--every", &s->every, 2, 1000},          {"--vocab-size", &s->vocab_size, 2, 4096},
      {"--vocab-frames", &s->vocab_frames, 1, 100000}, {"--max-features", &s->max_features, 1, 100000},
      {"--image-size", &s->image_size, 32, 8192},  {"--radius", &s->radius, 0, 1000},
      {"--max-frames", &s->max_frames, 2, std::numeric_limits<long>::max()},
  };
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    std::string v;
    if (a == "-h" || a == "--help") {
      out << kUsage;
      *rc = 0;
      return false;
    }
    if (a == "--images" || a == "--json" || a == "--save-vocab") {
      if (!NextValue(args, &i, &v)) {
        *rc = Usage(err, a + (a == "--images" ? " needs a directory" : " needs a file"));
        return false;
      }
      (a == "--images" ? s->images : a == "--json" ? s->json : s->save_vocab) = v;
      continue;
    }
    const CountOption* c = std::find_if(std::begin(counts), std::end(counts),
                                        [&](const CountOption& o) { return a == o.name; });
    if (c == std::end(counts)) {
      *rc = Usage(err, "unknown option '" + a + "'");
      return false;
    }
    if (!NextValue(args, &i, &v) || !ParseCount(v, c->min, c->max, c->value)) {
      *rc = Usage(err, a + " needs an integer in [" + std::to_string(c->min) + ", " + std::to_string(c->max) +
                           "], got '" + v + "'");
      return false;
    }
  }
  if (s->images.empty()) {
    *rc = Usage(err, "--images is required");
    return false;
  }
  if (s->json.empty()) {
    *rc = Usage(err, "--json is required");
    return false;
  }
  return true;
}

}  // namespace

int RunBowcalEval(const EvalArgs& args, std::ostream& out, std::ostream& err) {
  Settings s;
  int rc = 0;
  if (!ParseArgs(args, &s, out, err, &rc)) return rc;

  std::string error;
  std::vector<std::string> names = mapping::ListImageFiles(s.images, &error);
  if (!error.empty()) return Fail(err, error);
  if (s.max_frames > 0 && names.size() > static_cast<size_t>(s.max_frames)) names.resize(s.max_frames);
  std::vector<size_t> map_frames, query_frames;
  for (size_t f = 0; f < names.size(); ++f) {
    if (f % s.every == 0) map_frames.push_back(f);
    if (f % s.every == static_cast<size_t>(s.every / 2)) query_frames.push_back(f);
  }
  if (map_frames.size() < 2 || query_frames.empty()) {
    return Fail(err, s.images.string() + ": " + std::to_string(names.size()) +
                         " images, too few for map and query frames at --every " + std::to_string(s.every));
  }

  // SIFT on every frame used.
  matcher::FeatureExtractorOptions features;
  features.max_image_size = static_cast<int>(s.image_size);
  features.max_num_features = static_cast<int>(s.max_features);
  std::vector<BowDescriptors> descriptors(names.size());
  std::vector<double> extract_ms, descriptor_counts;
  err << "bowcal: SIFT on " << map_frames.size() + query_frames.size() << " of " << names.size() << " frames\n";
  std::vector<size_t> used_frames;
  std::merge(map_frames.begin(), map_frames.end(), query_frames.begin(), query_frames.end(),
             std::back_inserter(used_frames));
  for (size_t f : used_frames) {
    const auto t0 = Clock::now();
    const auto gray = matcher::LoadQueryImage(s.images / names[f], {}, &error);
    if (!gray) return Fail(err, names[f] + ": " + error);
    const matcher::QueryFeatures q = matcher::ExtractFeatures(*gray, features);
    // A frame without features (textureless) is an empty histogram: no information.
    descriptors[f] = q.descriptors.empty() ? BowDescriptors(0, sidechannel::kSiftDimension)
                                           : sidechannel::DescriptorsFromBytes(q.descriptors.ptr<uint8_t>(),
                                                                               q.descriptors.rows, q.descriptors.cols);
    extract_ms.push_back(Ms(t0, Clock::now()));
    descriptor_counts.push_back(static_cast<double>(q.descriptors.rows));
  }

  // Vocabulary on M map frames spread evenly over the walk.
  const size_t vocab_frames = std::min(map_frames.size(), static_cast<size_t>(s.vocab_frames));
  std::vector<size_t> training_frames;
  Eigen::Index rows = 0;
  for (size_t j = 0; j < vocab_frames; ++j) {
    training_frames.push_back(map_frames[j * map_frames.size() / vocab_frames]);
    rows += descriptors[training_frames.back()].rows();
  }
  BowDescriptors training(rows, sidechannel::kSiftDimension);
  rows = 0;
  for (size_t f : training_frames) {
    training.middleRows(rows, descriptors[f].rows()) = descriptors[f];
    rows += descriptors[f].rows();
  }
  sidechannel::VocabularyOptions vocab_options;
  vocab_options.num_words = static_cast<int>(s.vocab_size);
  sidechannel::VocabularyStats vocab_stats;
  const auto t_vocab = Clock::now();
  const auto vocabulary = sidechannel::Vocabulary::Train(training, vocab_options, &vocab_stats, &error);
  if (!vocabulary) return Fail(err, "vocabulary: " + error);
  const double vocab_s = Ms(t_vocab, Clock::now()) / 1000.0;
  err << "bowcal: " << s.vocab_size << " words from " << vocab_stats.descriptors_used << " descriptors of "
      << vocab_frames << " map frames, " << vocab_stats.iterations << " iterations, " << vocab_s << " s\n";
  if (!s.save_vocab.empty() && !vocabulary->Save(s.save_vocab, &error)) return Fail(err, error);

  std::vector<std::vector<BowHistogram>> nodes;
  for (size_t f : map_frames) nodes.push_back({*sidechannel::MakeBowHistogram(*vocabulary, descriptors[f], &error)});
  std::vector<BowHistogram> queries;
  std::vector<double> assign_ms, words_per_image;
  Truth truth;
  for (size_t f : query_frames) {
    const auto t0 = Clock::now();
    queries.push_back(*sidechannel::MakeBowHistogram(*vocabulary, descriptors[f], &error));
    assign_ms.push_back(Ms(t0, Clock::now()));
    words_per_image.push_back(static_cast<double>(queries.back().words.size()));
    truth.emplace_back();
    for (size_t i = 0; i < map_frames.size(); ++i) {
      const long gap = static_cast<long>(map_frames[i]) - static_cast<long>(f);
      if (std::labs(gap) <= s.radius) truth.back().push_back(i);
    }
  }
  double chance = 0.0;
  for (const auto& t : truth) chance += static_cast<double>(t.size()) / static_cast<double>(map_frames.size());
  chance /= static_cast<double>(truth.size());

  // Grid: pd x pf, each with every query's log-likelihoods; Fit adds the temperature.
  const FabMapOptions defaults;
  std::vector<Candidate> candidates;
  for (double pd : {0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95}) {
    for (double pf : {0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.15}) {
      FabMapOptions o = defaults;
      o.detection_probability = pd;
      o.false_positive_probability = pf;
      if (!o.Check(&error)) continue;
      const sidechannel::FabMapIndex index(vocabulary->NumWords(), nodes, o);
      candidates.push_back({o, ScoreAll(index, queries, nullptr)});
    }
  }
  std::vector<size_t> all(queries.size()), halves[2];
  std::iota(all.begin(), all.end(), 0);
  for (size_t q : all) halves[2 * q >= queries.size()].push_back(q);
  FabMapOptions best;
  double best_objective = 0.0;
  const Scores& fitted_scores = candidates[Fit(candidates, truth, all, &best, &best_objective)].scores;
  double new_place = 0.0;
  MeanLogTrue(fitted_scores, truth, all, best, &new_place);
  // Two-fold check by walk halves: fit on one half of the queries, score the other half.
  double heldout_log = 0.0, heldout_top1 = 0.0, heldout_top5 = 0.0;
  for (int h = 0; h < 2; ++h) {
    FabMapOptions o;
    double unused = 0.0;
    const Scores& sc = candidates[Fit(candidates, truth, halves[h], &o, &unused)].scores;
    const std::vector<size_t>& other = halves[1 - h];
    const double weight = static_cast<double>(other.size()) / static_cast<double>(all.size());
    heldout_log += weight * MeanLogTrue(sc, truth, other, o);
    heldout_top1 += weight * HitRate(sc, truth, other, 1);
    heldout_top5 += weight * HitRate(sc, truth, other, 5);
  }
  std::vector<double> score_ms;
  const sidechannel::FabMapIndex fitted(vocabulary->NumWords(), nodes, best);
  ScoreAll(fitted, queries, &score_ms);
  const sidechannel::FabMapIndex compiled(vocabulary->NumWords(), nodes, defaults);
  const Scores default_scores = ScoreAll(compiled, queries, nullptr);
  err << "bowcal: pd " << best.detection_probability << ", pf " << best.false_positive_probability << ", T "
      << best.temperature << ", top-1 " << HitRate(fitted_scores, truth, all, 1) << "\n";

  std::ostringstream json;
  json << "{\n"
       << "  \"data\": \"real images\",\n"
       << "  \"images\": " << JsonString(s.images.string()) << ",\n"
       << "  \"frames\": " << names.size() << ",\n"
       << "  \"map_frames\": " << map_frames.size() << ",\n"
       << "  \"query_frames\": " << query_frames.size() << ",\n"
       << "  \"every\": " << s.every << ",\n"
       << "  \"radius_frames\": " << s.radius << ",\n"
       << "  \"vocab_size\": " << s.vocab_size << ",\n"
       << "  \"vocab_frames\": " << vocab_frames << ",\n"
       << "  \"vocab_descriptors\": " << vocab_stats.descriptors_used << ",\n"
       << "  \"vocab_iterations\": " << vocab_stats.iterations << ",\n"
       << "  \"vocab_build_s\": " << JsonNumber(vocab_s) << ",\n"
       << "  \"max_features\": " << s.max_features << ",\n"
       << "  \"image_size\": " << s.image_size << ",\n"
       << "  \"descriptors_per_image_median\": " << JsonNumber(Median(descriptor_counts)) << ",\n"
       << "  \"words_per_query_median\": " << JsonNumber(Median(words_per_image)) << ",\n"
       << "  \"detection_probability\": " << JsonNumber(best.detection_probability) << ",\n"
       << "  \"false_positive_probability\": " << JsonNumber(best.false_positive_probability) << ",\n"
       << "  \"temperature\": " << JsonNumber(best.temperature) << ",\n"
       << "  \"new_place_probability\": " << JsonNumber(best.new_place_probability) << ",\n"
       << "  \"mean_log_prob_true\": " << JsonNumber(best_objective) << ",\n"
       << "  \"mean_new_place_posterior\": " << JsonNumber(new_place) << ",\n"
       << "  \"top1_hit_rate\": " << JsonNumber(HitRate(fitted_scores, truth, all, 1)) << ",\n"
       << "  \"top5_hit_rate\": " << JsonNumber(HitRate(fitted_scores, truth, all, 5)) << ",\n"
       << "  \"heldout_mean_log_prob_true\": " << JsonNumber(heldout_log) << ",\n"
       << "  \"heldout_top1_hit_rate\": " << JsonNumber(heldout_top1) << ",\n"
       << "  \"heldout_top5_hit_rate\": " << JsonNumber(heldout_top5) << ",\n"
       << "  \"default_mean_log_prob_true\": " << JsonNumber(MeanLogTrue(default_scores, truth, all, defaults))
       << ",\n"
       << "  \"default_top1_hit_rate\": " << JsonNumber(HitRate(default_scores, truth, all, 1)) << ",\n"
       << "  \"default_top5_hit_rate\": " << JsonNumber(HitRate(default_scores, truth, all, 5)) << ",\n"
       << "  \"chance_top1_hit_rate\": " << JsonNumber(chance) << ",\n"
       << "  \"sift_ms_per_image_median\": " << JsonNumber(Median(extract_ms)) << ",\n"
       << "  \"assign_ms_per_query_median\": " << JsonNumber(Median(assign_ms)) << ",\n"
       << "  \"score_ms_per_query_median\": " << JsonNumber(Median(score_ms)) << "\n"
       << "}\n";
  if (!WriteFileAtomically(s.json, json.str(), &error)) return Fail(err, error);
  err << "bowcal: wrote " << s.json.string() << "\n";
  out << json.str();
  return 0;
}

}  // namespace emloc::eval
