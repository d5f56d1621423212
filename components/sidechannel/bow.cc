#include "emloc/sidechannel/bow.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <numeric>
#include <random>
#include <stdexcept>

#include "emloc/core/file_util.h"
#include "emloc/core/map_format.h"

namespace emloc::sidechannel {

namespace {

constexpr char kMagic[8] = {'E', 'M', 'L', 'O', 'C', 'B', 'O', 'W'};
constexpr uint32_t kVersion = 1;
constexpr size_t kHeaderBytes = sizeof(kMagic) + 3 * 4;
// At most 65,536 words (a 32 MiB vocabulary): bounds what a file header can make Parse allocate.
constexpr uint32_t kMaxWords = 1u << 16;
// Rows per block in Assign: bounds the block x k distance matrix.
constexpr Eigen::Index kAssignBlock = 4096;

bool FiniteRow(const BowDescriptors& d, Eigen::Index r) { return d.row(r).allFinite(); }

// A uniform double in [0, 1) from the engine's raw output (portable across standard libraries).
double Uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

// Index of the nearest centre per row of x (squared L2; ties -> lower index); distances out.
void NearestCentres(const BowDescriptors& x, const BowDescriptors& centres, const Eigen::VectorXf& centre_norms,
                    std::vector<int>* nearest, std::vector<float>* squared_distance) {
  nearest->assign(x.rows(), -1);
  if (squared_distance != nullptr) squared_distance->assign(x.rows(), 0.0f);
  for (Eigen::Index begin = 0; begin < x.rows(); begin += kAssignBlock) {
    const Eigen::Index rows = std::min(kAssignBlock, x.rows() - begin);
    const auto block = x.middleRows(begin, rows);
    // |x - c|^2 = |x|^2 - 2 x.c + |c|^2; |x|^2 is the same for every centre of a row.
    Eigen::MatrixXf dot = block * centres.transpose();
    for (Eigen::Index r = 0; r < rows; ++r) {
      int best = 0;
      float best_d = centre_norms(0) - 2.0f * dot(r, 0);
      for (Eigen::Index c = 1; c < centres.rows(); ++c) {
        const float d = centre_norms(c) - 2.0f * dot(r, c);
        if (d < best_d) {
          best_d = d;
          best = static_cast<int>(c);
        }
      }
      (*nearest)[begin + r] = best;
      if (squared_distance != nullptr) {
        (*squared_distance)[begin + r] = std::max(0.0f, best_d + block.row(r).squaredNorm());
      }
    }
  }
}

// k-means++ seeding: the first centre uniformly, each next one with probability proportional to
// the squared distance to the nearest centre chosen so far.
BowDescriptors SeedCentres(const BowDescriptors& x, int k, std::mt19937_64& rng) {
  const Eigen::Index n = x.rows();
  BowDescriptors centres(k, x.cols());
  Eigen::Index first = static_cast<Eigen::Index>(rng() % static_cast<uint64_t>(n));
  centres.row(0) = x.row(first);
  Eigen::VectorXd d2 = (x.rowwise() - x.row(first)).rowwise().squaredNorm().cast<double>();
  for (int c = 1; c < k; ++c) {
    const double total = d2.sum();
    Eigen::Index pick = n - 1;
    if (total > 0.0) {
      const double u = Uniform01(rng) * total;
      double acc = 0.0;
      for (Eigen::Index i = 0; i < n; ++i) {
        acc += d2(i);
        if (acc > u) {
          pick = i;
          break;
        }
      }
    } else {
      pick = static_cast<Eigen::Index>(rng() % static_cast<uint64_t>(n));  // all points coincide
    }
    centres.row(c) = x.row(pick);
    d2 = d2.cwiseMin((x.rowwise() - x.row(pick)).rowwise().squaredNorm().cast<double>());
  }
  return centres;
}

}  // namespace

BowDescriptors DescriptorsFromBytes(const uint8_t* data, size_t rows, size_t dim) {
  BowDescriptors out(rows, dim);
  for (size_t i = 0; i < rows * dim; ++i) out.data()[i] = static_cast<float>(data[i]);
  return out;
}

bool VocabularyOptions::Check(std::string* error) const {
  if (num_words < 1 || static_cast<uint32_t>(num_words) > kMaxWords) {
    *error = "num_words must be in [1, 65536]";
    return false;
  }
  if (max_iterations < 1) {
    *error = "max_iterations must be >= 1";
    return false;
  }
  if (max_training_descriptors < static_cast<size_t>(num_words)) {
    *error = "max_training_descriptors must be >= num_words";
    return false;
  }
  return true;
}

std::optional<Vocabulary> Vocabulary::Train(const BowDescriptors& descriptors, const VocabularyOptions& options,
                                            VocabularyStats* stats, std::string* error) {
  VocabularyStats local;
  VocabularyStats& s = stats != nullptr ? *stats : local;
  s = VocabularyStats{};
  if (!options.Check(error)) {
    *error = "VocabularyOptions: " + *error;
    return std::nullopt;
  }
  if (descriptors.cols() != kSiftDimension) {
    *error = "descriptors have " + std::to_string(descriptors.cols()) + " columns, expected " +
             std::to_string(kSiftDimension);
    return std::nullopt;
  }
  std::vector<Eigen::Index> finite;
  for (Eigen::Index r = 0; r < descriptors.rows(); ++r) {
    if (FiniteRow(descriptors, r)) finite.push_back(r);
  }
  s.descriptors_skipped = descriptors.rows() - finite.size();
  if (finite.size() < static_cast<size_t>(options.num_words)) {
    *error = "only " + std::to_string(finite.size()) + " finite descriptors for " +
             std::to_string(options.num_words) + " words";
    return std::nullopt;
  }
  std::mt19937_64 rng(options.seed);
  if (finite.size() > options.max_training_descriptors) {
    // Partial Fisher-Yates with the raw engine output; the subset is kept in input order.
    for (size_t i = 0; i < options.max_training_descriptors; ++i) {
      const size_t j = i + static_cast<size_t>(rng() % (finite.size() - i));
      std::swap(finite[i], finite[j]);
    }
    finite.resize(options.max_training_descriptors);
    std::sort(finite.begin(), finite.end());
  }
  BowDescriptors x(finite.size(), kSiftDimension);
  for (size_t i = 0; i < finite.size(); ++i) x.row(i) = descriptors.row(finite[i]);
  s.descriptors_used = finite.size();

  BowDescriptors centres = SeedCentres(x, options.num_words, rng);
  std::vector<int> nearest, previous;
  std::vector<float> d2;
  for (int it = 0; it < options.max_iterations; ++it) {
    const Eigen::VectorXf norms = centres.rowwise().squaredNorm();
    NearestCentres(x, centres, norms, &nearest, &d2);
    s.iterations = it + 1;
    if (nearest == previous) break;
    previous = nearest;
    Eigen::MatrixXd sums = Eigen::MatrixXd::Zero(options.num_words, kSiftDimension);
    std::vector<size_t> sizes(options.num_words, 0);
    for (Eigen::Index i = 0; i < x.rows(); ++i) {
      sums.row(nearest[i]) += x.row(i).cast<double>();
      ++sizes[nearest[i]];
    }
    std::vector<bool> taken(x.rows(), false);
    for (int c = 0; c < options.num_words; ++c) {
      if (sizes[c] > 0) {
        centres.row(c) = (sums.row(c) / static_cast<double>(sizes[c])).cast<float>();
        continue;
      }
      // Empty cluster: move it to the point farthest from its centre (lowest index on ties).
      Eigen::Index far = -1;
      for (Eigen::Index i = 0; i < x.rows(); ++i) {
        if (!taken[i] && (far < 0 || d2[i] > d2[far])) far = i;
      }
      taken[far] = true;
      d2[far] = 0.0f;
      centres.row(c) = x.row(far);
    }
  }
  const Eigen::VectorXf norms = centres.rowwise().squaredNorm();
  NearestCentres(x, centres, norms, &nearest, &d2);
  s.mean_squared_distance = std::accumulate(d2.begin(), d2.end(), 0.0) / static_cast<double>(d2.size());
  return Vocabulary(std::move(centres));
}

Vocabulary::Vocabulary(BowDescriptors centres) : centres_(std::move(centres)) {
  if (centres_.rows() < 1 || centres_.rows() > kMaxWords || centres_.cols() != kSiftDimension) {
    throw std::invalid_argument("Vocabulary: centres must be 1..65536 rows of " + std::to_string(kSiftDimension));
  }
  if (!centres_.allFinite()) throw std::invalid_argument("Vocabulary: non-finite centre");
  squared_norms_ = centres_.rowwise().squaredNorm();
}

std::vector<int> Vocabulary::Assign(const BowDescriptors& descriptors) const {
  if (descriptors.cols() != kSiftDimension && descriptors.rows() > 0) {
    throw std::invalid_argument("Vocabulary::Assign: descriptors have " + std::to_string(descriptors.cols()) +
                                " columns, expected " + std::to_string(kSiftDimension));
  }
  std::vector<Eigen::Index> finite;
  for (Eigen::Index r = 0; r < descriptors.rows(); ++r) {
    if (FiniteRow(descriptors, r)) finite.push_back(r);
  }
  std::vector<int> out(descriptors.rows(), -1);
  if (finite.empty()) return out;
  BowDescriptors x(finite.size(), kSiftDimension);
  for (size_t i = 0; i < finite.size(); ++i) x.row(i) = descriptors.row(finite[i]);
  std::vector<int> nearest;
  NearestCentres(x, centres_, squared_norms_, &nearest, nullptr);
  for (size_t i = 0; i < finite.size(); ++i) out[finite[i]] = nearest[i];
  return out;
}

std::string Vocabulary::Serialize() const {
  std::string out(kMagic, sizeof(kMagic));
  core::AppendU32(kVersion, &out);
  core::AppendU32(static_cast<uint32_t>(centres_.cols()), &out);
  core::AppendU32(static_cast<uint32_t>(centres_.rows()), &out);
  for (Eigen::Index i = 0; i < centres_.size(); ++i) {
    uint32_t bits = 0;
    std::memcpy(&bits, centres_.data() + i, sizeof(bits));
    core::AppendU32(bits, &out);
  }
  core::AppendU32(core::Crc32(out.data(), out.size()), &out);
  return out;
}

std::optional<Vocabulary> Vocabulary::Parse(std::istream& in, std::string* error) {
  std::string bytes(kHeaderBytes, '\0');
  if (!in.read(&bytes[0], static_cast<std::streamsize>(kHeaderBytes))) {
    *error = "vocabulary truncated: " + std::to_string(in.gcount()) + " bytes, header needs " +
             std::to_string(kHeaderBytes);
    return std::nullopt;
  }
  if (std::memcmp(bytes.data(), kMagic, sizeof(kMagic)) != 0) {
    *error = "not a vocabulary file (bad magic)";
    return std::nullopt;
  }
  const uint32_t version = core::DecodeU32(bytes.data() + 8);
  const uint32_t dim = core::DecodeU32(bytes.data() + 12);
  const uint32_t words = core::DecodeU32(bytes.data() + 16);
  if (version != kVersion) {
    *error = "unsupported vocabulary version " + std::to_string(version);
    return std::nullopt;
  }
  if (dim != static_cast<uint32_t>(kSiftDimension)) {
    *error = "vocabulary dimension " + std::to_string(dim) + ", expected " + std::to_string(kSiftDimension);
    return std::nullopt;
  }
  if (words < 1 || words > kMaxWords) {
    *error = "vocabulary word count " + std::to_string(words) + " outside [1, 65536]";
    return std::nullopt;
  }
  const size_t payload = static_cast<size_t>(words) * dim * 4 + 4;
  bytes.resize(kHeaderBytes + payload);
  if (!in.read(&bytes[kHeaderBytes], static_cast<std::streamsize>(payload))) {
    *error = "vocabulary truncated: " + std::to_string(kHeaderBytes + in.gcount()) + " of " +
             std::to_string(bytes.size()) + " bytes";
    return std::nullopt;
  }
  if (in.peek() != std::char_traits<char>::eof()) {
    *error = "trailing bytes after the vocabulary";
    return std::nullopt;
  }
  const size_t body = bytes.size() - 4;
  if (core::Crc32(bytes.data(), body) != core::DecodeU32(bytes.data() + body)) {
    *error = "vocabulary checksum mismatch (corrupt file)";
    return std::nullopt;
  }
  BowDescriptors centres(words, dim);
  for (Eigen::Index i = 0; i < centres.size(); ++i) {
    const uint32_t bits = core::DecodeU32(bytes.data() + kHeaderBytes + 4 * i);
    std::memcpy(centres.data() + i, &bits, sizeof(bits));
  }
  if (!centres.allFinite()) {
    *error = "vocabulary has a non-finite centre";
    return std::nullopt;
  }
  return Vocabulary(std::move(centres));
}

bool Vocabulary::Save(const std::filesystem::path& path, std::string* error) const {
  return core::WriteFileAtomically(path, Serialize(), error);
}

std::optional<Vocabulary> Vocabulary::Load(const std::filesystem::path& path, std::string* error) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    *error = "cannot open " + path.string();
    return std::nullopt;
  }
  std::optional<Vocabulary> v = Parse(in, error);
  if (!v) *error = path.string() + ": " + *error;
  return v;
}

std::optional<BowHistogram> MakeBowHistogram(const Vocabulary& vocabulary, const BowDescriptors& descriptors,
                                             std::string* error) {
  if (descriptors.rows() > 0 && descriptors.cols() != kSiftDimension) {
    *error = "descriptors have " + std::to_string(descriptors.cols()) + " columns, expected " +
             std::to_string(kSiftDimension);
    return std::nullopt;
  }
  std::vector<uint32_t> counts(vocabulary.NumWords(), 0);
  BowHistogram h;
  for (int w : vocabulary.Assign(descriptors)) {
    if (w < 0) {
      ++h.skipped;
    } else {
      ++counts[w];
    }
  }
  for (size_t w = 0; w < counts.size(); ++w) {
    if (counts[w] == 0) continue;
    h.words.push_back(static_cast<uint32_t>(w));
    h.counts.push_back(counts[w]);
  }
  return h;
}

bool FabMapOptions::Check(std::string* error) const {
  const double pd = detection_probability, pf = false_positive_probability;
  if (!(pf > 0.0) || !(pf < pd) || !(pd < 1.0)) {
    *error = "need 0 < false_positive_probability < detection_probability < 1";
    return false;
  }
  if (!(temperature > 0.0) || !std::isfinite(temperature)) {
    *error = "temperature must be positive and finite";
    return false;
  }
  if (!(new_place_probability >= 0.0) || !(new_place_probability < 1.0)) {
    *error = "new_place_probability must be in [0, 1)";
    return false;
  }
  if (min_word_count < 1) {
    *error = "min_word_count must be >= 1";
    return false;
  }
  return true;
}

double NormaliseFabMap(const std::vector<double>& log_likelihoods, double new_place_log_likelihood,
                       const FabMapOptions& options, std::vector<double>* posterior) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("NormaliseFabMap: " + error);
  posterior->assign(log_likelihoods.size(), 0.0);
  if (log_likelihoods.empty()) return 1.0;
  const double t = options.temperature;
  const double node_log_prior =
      std::log1p(-options.new_place_probability) - std::log(static_cast<double>(log_likelihoods.size()));
  const double new_log = options.new_place_probability > 0.0
                             ? new_place_log_likelihood / t + std::log(options.new_place_probability)
                             : -std::numeric_limits<double>::infinity();
  double peak = new_log;
  for (double l : log_likelihoods) peak = std::max(peak, l / t + node_log_prior);
  double total = std::exp(new_log - peak);
  for (size_t i = 0; i < log_likelihoods.size(); ++i) {
    (*posterior)[i] = std::exp(log_likelihoods[i] / t + node_log_prior - peak);
    total += (*posterior)[i];
  }
  for (double& p : *posterior) p /= total;
  return std::exp(new_log - peak) / total;
}

void FabMapIndex::WordTerms(double prior, uint32_t k, uint32_t n, double* log_p1, double* log_p0) const {
  const double pd = options_.detection_probability, pf = options_.false_positive_probability;
  // p(e=1 | seen k of n) by Bayes in log space (n can be large).
  const double log_exists = std::log(prior) + k * std::log(pd) + (n - k) * std::log1p(-pd);
  const double log_absent = std::log1p(-prior) + k * std::log(pf) + (n - k) * std::log1p(-pf);
  const double exists = 1.0 / (1.0 + std::exp(log_absent - log_exists));
  const double p1 = pd * exists + pf * (1.0 - exists);
  *log_p1 = std::log(p1);
  *log_p0 = std::log1p(-p1);
}

std::vector<uint32_t> FabMapIndex::ObservedWords(const BowHistogram& query) const {
  if (query.words.size() != query.counts.size()) {
    throw std::invalid_argument("FabMapIndex: histogram with " + std::to_string(query.words.size()) + " words and " +
                                std::to_string(query.counts.size()) + " counts");
  }
  std::vector<uint32_t> out;
  for (size_t j = 0; j < query.words.size(); ++j) {
    if (query.words[j] >= static_cast<uint32_t>(num_words_)) {
      throw std::invalid_argument("FabMapIndex: query word " + std::to_string(query.words[j]) +
                                  " outside the vocabulary of " + std::to_string(num_words_));
    }
    if (query.counts[j] >= options_.min_word_count) out.push_back(query.words[j]);
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

FabMapIndex::FabMapIndex(int num_words, const std::vector<std::vector<BowHistogram>>& nodes,
                         const FabMapOptions& options)
    : options_(options), num_words_(num_words) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("FabMapOptions: " + error);
  if (num_words < 1) throw std::invalid_argument("FabMapIndex: num_words must be >= 1");
  const size_t k_words = static_cast<size_t>(num_words);
  // Per node: in how many of its images each word was observed (CSR), and document frequencies.
  std::vector<uint32_t> document_frequency(k_words, 0);
  size_t map_images = 0;
  node_offsets_.push_back(0);
  std::vector<uint32_t> seen(k_words, 0);
  for (const auto& images : nodes) {
    std::vector<uint32_t> touched;
    for (const BowHistogram& h : images) {
      for (uint32_t w : ObservedWords(h)) {
        if (seen[w]++ == 0) touched.push_back(w);
        ++document_frequency[w];
      }
    }
    std::sort(touched.begin(), touched.end());
    for (uint32_t w : touched) {
      node_words_.push_back(w);
      node_word_counts_.push_back(seen[w]);
      seen[w] = 0;
    }
    node_offsets_.push_back(node_words_.size());
    node_images_.push_back(static_cast<uint32_t>(images.size()));
    map_images += images.size();
  }
  prior_.resize(k_words);
  for (size_t w = 0; w < k_words; ++w) {
    prior_[w] = (document_frequency[w] + 1.0) / (static_cast<double>(map_images) + 2.0);
  }
  image_counts_ = node_images_;
  std::sort(image_counts_.begin(), image_counts_.end());
  image_counts_.erase(std::unique(image_counts_.begin(), image_counts_.end()), image_counts_.end());
  // Unseen-word terms per distinct image count: the default every node starts from.
  unseen_delta_.resize(image_counts_.size() * k_words);
  std::vector<double> unseen_p0(image_counts_.size() * k_words);
  std::vector<double> all_unseen(image_counts_.size(), 0.0);
  for (size_t c = 0; c < image_counts_.size(); ++c) {
    for (size_t w = 0; w < k_words; ++w) {
      double p1, p0;
      WordTerms(prior_[w], 0, image_counts_[c], &p1, &p0);
      unseen_delta_[c * k_words + w] = p1 - p0;
      unseen_p0[c * k_words + w] = p0;
      all_unseen[c] += p0;
    }
  }
  postings_.resize(k_words);
  for (size_t i = 0; i < nodes.size(); ++i) {
    const size_t c = std::lower_bound(image_counts_.begin(), image_counts_.end(), node_images_[i]) -
                     image_counts_.begin();
    node_count_index_.push_back(static_cast<uint32_t>(c));
    double base = all_unseen[c];
    for (size_t j = node_offsets_[i]; j < node_offsets_[i + 1]; ++j) {
      const uint32_t w = node_words_[j];
      double p1, p0;
      WordTerms(prior_[w], node_word_counts_[j], node_images_[i], &p1, &p0);
      base += p0 - unseen_p0[c * k_words + w];
      postings_[w].push_back({static_cast<uint32_t>(i), (p1 - p0) - unseen_delta_[c * k_words + w]});
    }
    node_base_.push_back(base);
  }
  // The mean-field place: existence = the prior, i.e. a node with no images.
  new_delta_.resize(k_words);
  for (size_t w = 0; w < k_words; ++w) {
    double p1, p0;
    WordTerms(prior_[w], 0, 0, &p1, &p0);
    new_delta_[w] = p1 - p0;
    new_base_ += p0;
  }
}

void FabMapIndex::Score(const BowHistogram& query, std::vector<double>* log_likelihoods,
                        double* new_place_log_likelihood) const {
  const std::vector<uint32_t> observed = ObservedWords(query);
  log_likelihoods->assign(NumNodes(), 0.0);
  *new_place_log_likelihood = 0.0;
  if (observed.empty()) return;  // no information (file comment)
  const size_t k_words = static_cast<size_t>(num_words_);
  std::vector<double> shift(image_counts_.size(), 0.0);
  double new_ll = new_base_;
  for (uint32_t w : observed) {
    for (size_t c = 0; c < image_counts_.size(); ++c) shift[c] += unseen_delta_[c * k_words + w];
    new_ll += new_delta_[w];
  }
  double* out = log_likelihoods->data();
  for (size_t i = 0; i < NumNodes(); ++i) out[i] = node_base_[i] + shift[node_count_index_[i]];
  for (uint32_t w : observed) {
    for (const Posting& p : postings_[w]) out[p.node] += p.correction;
  }
  *new_place_log_likelihood = new_ll;
}

double FabMapIndex::ScoreOne(const BowHistogram& query, size_t node) const {
  if (node >= NumNodes()) throw std::invalid_argument("FabMapIndex::ScoreOne: node out of range");
  const std::vector<uint32_t> observed = ObservedWords(query);
  if (observed.empty()) return 0.0;
  std::vector<uint32_t> node_k(num_words_, 0);
  for (size_t j = node_offsets_[node]; j < node_offsets_[node + 1]; ++j) node_k[node_words_[j]] = node_word_counts_[j];
  double ll = 0.0;
  size_t next = 0;
  for (uint32_t w = 0; w < static_cast<uint32_t>(num_words_); ++w) {
    double p1, p0;
    WordTerms(prior_[w], node_k[w], node_images_[node], &p1, &p0);
    const bool z = next < observed.size() && observed[next] == w;
    if (z) ++next;
    ll += z ? p1 : p0;
  }
  return ll;
}

double FabMapIndex::Posterior(const BowHistogram& query, std::vector<double>* posterior) const {
  std::vector<double> ll;
  double new_ll = 0.0;
  Score(query, &ll, &new_ll);
  return NormaliseFabMap(ll, new_ll, options_, posterior);
}

}  // namespace emloc::sidechannel
