#pragma once

// The image side channel (issue 4, optional modality; DESIGN.md: "image ∝ FAB-MAP-style
// likelihood"): a bag of visual words over a small k-means vocabulary of SIFT descriptors, and a
// FAB-MAP-style normalised likelihood p(L_i | Z) of the map's nodes given one query image.
//
// FAB-MAP (Cummins & Newman, "FAB-MAP: Probabilistic Localization and Mapping in the Space of
// Appearance", IJRR 2008) in the form used here:
//   - an image is a binary observation Z = (z_1 .. z_K): z_w = 1 when visual word w occurs in it
//     (at least min_word_count descriptors assigned to w);
//   - each word has a hidden existence e_w at a place; the detector model is
//     p(z=1 | e=1) = pd (detection_probability), p(z=1 | e=0) = pf (false_positive_probability);
//   - the existence probability at node i follows from the node's own images by Bayes: a word seen
//     in k of the node's n images has
//       p(e=1 | Z_i) = P pd^k (1-pd)^(n-k) / (P pd^k (1-pd)^(n-k) + (1-P) pf^k (1-pf)^(n-k)),
//     with the prior P = p(e_w = 1) the word's Laplace-smoothed document frequency over all map
//     images, (df_w + 1) / (M + 2) (FAB-MAP learns that prior from training data);
//   - p(z_w | L_i) = sum_e p(z_w | e) p(e | Z_i), and the words are taken as INDEPENDENT given the
//     place (naive Bayes): FAB-MAP's Chow-Liu tree over word co-occurrence is replaced by
//     independence, so log p(Z | L_i) = sum over ALL K words of log p(z_w | L_i). Independence
//     over-counts correlated words and makes the posterior over-confident; the temperature T
//     (log-likelihoods divided by T before normalising) is the calibrated correction;
//   - normalisation with a mean-field "new place" (FAB-MAP's "average place"): a place whose
//     existence probabilities are the priors P, with prior mass p_new (new_place_probability)
//     against (1 - p_new) spread uniformly over the N map nodes:
//       p(L_i | Z) = l_i (1 - p_new) / N / (sum_j l_j (1 - p_new) / N + l_new p_new),
//     l = exp(log p(Z | L) / T). The node posteriors sum to 1 - p(new | Z) <= 1.
//
// Defaults: calibrated by `emloc_eval bowcal` on the real corridor frames
// (/work/shared/data/corridor/floor1, 500 frames: map = the 250 even frames, one node each,
// queries = the 250 odd frames, true place = a map frame within +-2 frames; 256 words from 25 map
// frames, SIFT at 480 px, <= 500 features, median 142 per image, 95 words observed per query).
// The grid fit (pd x pf x T, maximum mean log-probability of the true place) gives pd 0.8, pf 0.1,
// T 2.74: top-1 0.772, top-5 0.992 (chance top-1 0.008), mean log p(true place | Z) -0.53; fitted
// on one half of the walk and scored on the other, top-1 0.78. Command, all numbers and other
// settings: tools/eval/README.md ("Image side channel").
//
// Inputs: descriptors are rows of kSiftDimension floats (OpenCV / COLMAP SIFT, any consistent
// scale: the vocabulary file does not record the convention, so quantise with the one it was
// trained on; bowcal uses matcher::ExtractFeatures' RootSIFT bytes). Non-finite rows are
// skipped and counted, a wrong dimension is an error (nullopt plus a message) when building a
// vocabulary or a histogram; an empty query (no word observed) carries no information: every
// log-likelihood is 0, so the posterior is the prior. A node without images scores like the
// mean-field new place. Word ids that are not in the vocabulary, or a histogram
// whose words and counts differ in length, are a broken precondition (std::invalid_argument).
// FabMapIndex is immutable after construction; Score may run on several threads at once.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <istream>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace emloc::sidechannel {

constexpr int kSiftDimension = 128;

// One descriptor per row.
using BowDescriptors = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// rows x dim bytes (row-major, e.g. an 8-bit OpenCV / COLMAP descriptor matrix) as floats; data
// may be null when rows is 0.
BowDescriptors DescriptorsFromBytes(const uint8_t* data, size_t rows, size_t dim);

struct VocabularyOptions {
  int num_words = 256;        // k, the number of visual words (cluster centres)
  int max_iterations = 25;    // Lloyd iterations at most (stops earlier when no assignment changes)
  uint64_t seed = 20261213;   // k-means++ seeding and training subsample
  // Above this many finite descriptors a seeded random subset is clustered (k-means++ costs
  // O(k n d), each Lloyd iteration the same).
  size_t max_training_descriptors = 20000;
  bool Check(std::string* error) const;
};

struct VocabularyStats {
  size_t descriptors_used = 0;     // clustered (after skipping and subsampling)
  size_t descriptors_skipped = 0;  // non-finite rows
  int iterations = 0;              // Lloyd iterations run
  double mean_squared_distance = 0.0;  // to the nearest centre, after the last iteration
};

// k visual words: cluster centres in descriptor space.
class Vocabulary {
 public:
  // k-means over the finite rows (k-means++ seeding, Arthur & Vassilvitskii 2007, then Lloyd).
  // Written with Eigen rather than cv::kmeans so the sidechannel library stays OpenCV-free
  // (DESIGN.md layering: it links Eigen, Ceres and core only) and so the result depends only on
  // the seed: random numbers come straight from std::mt19937_64 (no std:: distributions, whose
  // algorithms differ between standard libraries), ties go to the lower centre index, and an
  // empty cluster is re-seeded with the point farthest from its centre. (Bit-identical for one
  // build on one CPU; another SIMD width can round the float distances differently and flip a
  // near-tie.) nullopt with *error for
  // a dimension other than kSiftDimension, invalid options or fewer finite rows than num_words.
  static std::optional<Vocabulary> Train(const BowDescriptors& descriptors, const VocabularyOptions& options,
                                         VocabularyStats* stats, std::string* error);

  // From given centres (1..65536 x kSiftDimension, finite); throws std::invalid_argument else.
  explicit Vocabulary(BowDescriptors centres);

  int NumWords() const { return static_cast<int>(centres_.rows()); }
  const BowDescriptors& centres() const { return centres_; }

  // The nearest centre (squared L2, brute force: k <= ~1024 needs no tree) of each row; -1 for a
  // non-finite row. Throws std::invalid_argument when the dimension is not kSiftDimension.
  std::vector<int> Assign(const BowDescriptors& descriptors) const;

  // File format (little-endian): "EMLOCBOW" | u32 version 1 | u32 dimension | u32 num_words |
  // num_words x dimension float32 centres | u32 CRC-32 of all preceding bytes.
  std::string Serialize() const;
  // Validates magic, version, dimension, sizes (before allocating), finiteness and the CRC;
  // nullopt with a one-line *error otherwise.
  static std::optional<Vocabulary> Parse(std::istream& in, std::string* error);
  // Atomic (temporary + rename, core::WriteFileAtomically).
  bool Save(const std::filesystem::path& path, std::string* error) const;
  static std::optional<Vocabulary> Load(const std::filesystem::path& path, std::string* error);

 private:
  BowDescriptors centres_;
  Eigen::VectorXf squared_norms_;  // |c_j|^2
};

// Word counts of one image: sorted unique word ids with their descriptor counts (>= 1).
struct BowHistogram {
  std::vector<uint32_t> words;
  std::vector<uint32_t> counts;  // parallel to words
  size_t skipped = 0;            // non-finite descriptors, not counted
  bool Empty() const { return words.empty(); }
};

// Assigns every finite row to its word. nullopt with *error for a wrong dimension.
std::optional<BowHistogram> MakeBowHistogram(const Vocabulary& vocabulary, const BowDescriptors& descriptors,
                                             std::string* error);

struct FabMapOptions {
  // The calibrated values (file comment); bowcal fits pd, pf and T jointly.
  double detection_probability = 0.8;       // pd = p(z=1 | e=1)
  double false_positive_probability = 0.1;  // pf = p(z=1 | e=0), < pd
  double temperature = 2.74;                // T: log-likelihoods / T before normalising
  // p_new, prior mass of the mean-field new place; not fitted (bowcal's queries are all revisits,
  // so the fit would drive it to 0): 0.1 keeps a tenth of the prior for "somewhere not mapped".
  double new_place_probability = 0.1;
  uint32_t min_word_count = 1;  // z_w = 1 when >= this many descriptors fell on w
  bool Check(std::string* error) const;
};

// The node posteriors p(L_i | Z) from log p(Z | L_i) and log p(Z | L_new) (file comment);
// returns p(new | Z). Log-sum-exp, so any finite log-likelihoods work. Empty input: returns 1.
// Throws std::invalid_argument for options that fail Check().
double NormaliseFabMap(const std::vector<double>& log_likelihoods, double new_place_log_likelihood,
                       const FabMapOptions& options, std::vector<double>* posterior);

// Batch FAB-MAP-style scoring of one query image against many nodes. Every node's
// log-likelihood is split into a part that needs no query (all words unobserved), computed once,
// plus, per observed query word, the change from "unobserved" to "observed". That change is the
// same for every node that never saw the word and has the same number of images n, so it is
// summed once per distinct n; nodes that saw the word get a per-node correction from the word's
// postings (an inverted index). Cost per query: O(query words x distinct n + postings of the
// query words + nodes). Score equals ScoreOne node by node (up to rounding).
class FabMapIndex {
 public:
  // nodes[i] = the images (histograms) of node i, possibly none. Throws std::invalid_argument for
  // invalid options or a word id >= num_words.
  FabMapIndex(int num_words, const std::vector<std::vector<BowHistogram>>& nodes, const FabMapOptions& options);

  size_t NumNodes() const { return node_base_.size(); }
  const FabMapOptions& options() const { return options_; }

  // log_likelihoods->at(i) = log p(Z | L_i) (nats, before the temperature), and the mean-field
  // new place's log p(Z | L_new).
  void Score(const BowHistogram& query, std::vector<double>* log_likelihoods,
             double* new_place_log_likelihood) const;
  // The same for one node, directly as the sum over all words (the reference for Score).
  double ScoreOne(const BowHistogram& query, size_t node) const;
  // Score + NormaliseFabMap; returns p(new | Z).
  double Posterior(const BowHistogram& query, std::vector<double>* posterior) const;

 private:
  struct Posting {
    uint32_t node;
    double correction;  // delta(seen k of n) - delta(unseen, n): log-odds of z=1, node vs default
  };
  // log p(z=1 | L), log p(z=0 | L) for a word with prior P seen k times in n images.
  void WordTerms(double prior, uint32_t k, uint32_t n, double* log_p1, double* log_p0) const;
  std::vector<uint32_t> ObservedWords(const BowHistogram& query) const;

  FabMapOptions options_;
  int num_words_ = 0;
  std::vector<double> prior_;                  // P_w
  std::vector<uint32_t> image_counts_;         // distinct n, sorted
  std::vector<uint32_t> node_count_index_;     // node -> index into image_counts_
  std::vector<double> unseen_delta_;           // [count index][word]: log p1 - log p0, unseen
  std::vector<double> node_base_;              // log p(all words unobserved | L_i)
  std::vector<std::vector<Posting>> postings_;  // per word
  std::vector<double> new_delta_;              // per word, the mean-field place
  double new_base_ = 0.0;
  // Node i's observed words and in how many of its images (CSR), for ScoreOne.
  std::vector<size_t> node_offsets_;
  std::vector<uint32_t> node_words_, node_word_counts_;
  std::vector<uint32_t> node_images_;
};

}  // namespace emloc::sidechannel
