#include "emloc/localizer/svm_ranking.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <stdexcept>
#include <unordered_map>

#include <opencv2/core.hpp>
#include <opencv2/ml.hpp>

namespace emloc::localizer {

bool SvmRankingOptions::Check(std::string* error) const {
  if (!(cell_size_m > 0.0) || !std::isfinite(cell_size_m)) {
    *error = "cell_size_m must be positive";
    return false;
  }
  if (min_samples_per_cell < 1) {
    *error = "min_samples_per_cell must be >= 1";
    return false;
  }
  if (max_aps < 1) {
    *error = "max_aps must be >= 1";
    return false;
  }
  if (!(max_rssi_dbm > missing_rssi_dbm) || !std::isfinite(max_rssi_dbm) || !std::isfinite(missing_rssi_dbm)) {
    *error = "need missing_rssi_dbm < max_rssi_dbm";
    return false;
  }
  if (!(c > 0.0) || !(gamma > 0.0) || !std::isfinite(c) || !std::isfinite(gamma)) {
    *error = "c and gamma must be positive";
    return false;
  }
  return true;
}

SvmRanking::~SvmRanking() = default;

std::vector<float> SvmRanking::Features(const sidechannel::WifiFingerprint& fp) const {
  std::vector<float> f(feature_bssids_.size(), 0.0f);
  const double span = options_.max_rssi_dbm - options_.missing_rssi_dbm;
  for (const auto& ap : fp.aps) {
    auto it = std::lower_bound(feature_bssids_.begin(), feature_bssids_.end(), ap.bssid);
    if (it == feature_bssids_.end() || *it != ap.bssid) continue;
    const double v = (ap.mean_dbm - options_.missing_rssi_dbm) / span;
    f[static_cast<size_t>(feature_index_[it - feature_bssids_.begin()])] = static_cast<float>(std::clamp(v, 0.0, 1.0));
  }
  return f;
}

SvmRanking::SvmRanking(const LocalizerMap& map, const std::vector<SvmTrainingSample>& samples,
                       const SvmRankingOptions& options)
    : options_(options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("SvmRankingOptions: " + error);
  // Feature APs: the most frequently seen ones.
  std::unordered_map<uint64_t, int> seen;
  std::vector<const SvmTrainingSample*> usable;
  for (const auto& s : samples) {
    if (s.wifi.Empty()) continue;
    if (!s.position_m.allFinite()) throw std::invalid_argument("SvmRanking: non-finite training position");
    for (const auto& ap : s.wifi.aps) {
      if (!std::isfinite(ap.mean_dbm)) throw std::invalid_argument("SvmRanking: non-finite training RSSI");
      ++seen[ap.bssid];
    }
    usable.push_back(&s);
  }
  std::vector<std::pair<int, uint64_t>> by_count;
  for (const auto& [b, n] : seen) by_count.emplace_back(-n, b);
  std::sort(by_count.begin(), by_count.end());
  if (by_count.size() > static_cast<size_t>(options.max_aps)) by_count.resize(options.max_aps);
  std::vector<std::pair<uint64_t, int>> bssid_index;
  for (size_t i = 0; i < by_count.size(); ++i) bssid_index.emplace_back(by_count[i].second, static_cast<int>(i));
  std::sort(bssid_index.begin(), bssid_index.end());
  for (const auto& [b, i] : bssid_index) {
    feature_bssids_.push_back(b);
    feature_index_.push_back(i);
  }
  // Cells.
  std::map<std::pair<int64_t, int64_t>, std::vector<size_t>> cells;
  for (size_t i = 0; i < usable.size(); ++i) {
    const auto& p = usable[i]->position_m;
    cells[{static_cast<int64_t>(std::floor(p.x() / options.cell_size_m)),
           static_cast<int64_t>(std::floor(p.y() / options.cell_size_m))}]
        .push_back(i);
  }
  std::vector<int> label(usable.size(), -1);
  std::vector<Eigen::Vector2d> centroids;
  for (const auto& [key, members] : cells) {
    if (members.size() < static_cast<size_t>(options.min_samples_per_cell)) continue;
    Eigen::Vector2d c = Eigen::Vector2d::Zero();
    for (size_t i : members) {
      c += usable[i]->position_m;
      label[i] = static_cast<int>(centroids.size());
    }
    centroids.push_back(c / static_cast<double>(members.size()));
  }
  if (centroids.size() < 2 || feature_bssids_.empty()) {
    throw std::invalid_argument("SvmRanking: need at least two cells with enough WiFi training scans");
  }
  // Training matrix over the labelled samples.
  std::vector<size_t> rows;
  for (size_t i = 0; i < usable.size(); ++i) {
    if (label[i] >= 0) rows.push_back(i);
  }
  cv::Mat x(static_cast<int>(rows.size()), static_cast<int>(feature_bssids_.size()), CV_32F);
  for (size_t r = 0; r < rows.size(); ++r) {
    const std::vector<float> f = Features(usable[rows[r]]->wifi);
    std::copy(f.begin(), f.end(), x.ptr<float>(static_cast<int>(r)));
  }
  for (size_t c = 0; c < centroids.size(); ++c) {
    cell_nodes_.push_back(map.NearestNode(centroids[c]));
    cv::Mat y(static_cast<int>(rows.size()), 1, CV_32S);
    for (size_t r = 0; r < rows.size(); ++r) y.at<int>(static_cast<int>(r)) = label[rows[r]] == static_cast<int>(c) ? 1 : -1;
    cv::Ptr<cv::ml::SVM> svm = cv::ml::SVM::create();
    svm->setType(cv::ml::SVM::C_SVC);
    svm->setKernel(cv::ml::SVM::RBF);
    svm->setC(options.c);
    svm->setGamma(options.gamma);
    // One cell against all others is heavily imbalanced; without class weights the SVMs learn
    // "never this cell" and their decision values rank cells by bias alone.
    int positives = 0;
    for (size_t r = 0; r < rows.size(); ++r) positives += label[rows[r]] == static_cast<int>(c);
    cv::Mat weights = (cv::Mat_<double>(2, 1) << 1.0,
                       double(rows.size() - positives) / std::max(1, positives));  // labels -1, +1
    svm->setClassWeights(weights);
    svm->setTermCriteria(cv::TermCriteria(cv::TermCriteria::MAX_ITER + cv::TermCriteria::EPS, 1000, 1e-3));
    svm->train(x, cv::ml::ROW_SAMPLE, y);
    // Orientation of the raw decision value: larger must mean "this cell".
    cv::Mat raw;
    svm->predict(x, raw, cv::ml::StatModel::RAW_OUTPUT);
    double pos = 0.0, neg = 0.0;
    int np = 0, nn = 0;
    for (size_t r = 0; r < rows.size(); ++r) {
      (y.at<int>(static_cast<int>(r)) > 0 ? pos : neg) += raw.at<float>(static_cast<int>(r));
      (y.at<int>(static_cast<int>(r)) > 0 ? np : nn) += 1;
    }
    sign_.push_back((np ? pos / np : 0.0) >= (nn ? neg / nn : 0.0) ? 1.0f : -1.0f);
    svms_.push_back(std::shared_ptr<cv::ml::SVM>(svm));
  }
}

std::vector<uint32_t> SvmRanking::Rank(const SideChannelObservation& observation, size_t k) const {
  if (!observation.wifi || observation.wifi->Empty()) return {};
  for (const auto& ap : observation.wifi->aps) {
    if (!std::isfinite(ap.mean_dbm)) throw std::invalid_argument("SvmRanking: non-finite WiFi fingerprint");
  }
  const std::vector<float> f = Features(*observation.wifi);
  const cv::Mat x(1, static_cast<int>(f.size()), CV_32F, const_cast<float*>(f.data()));
  std::vector<std::pair<float, uint32_t>> scored;
  for (size_t c = 0; c < svms_.size(); ++c) {
    cv::Mat raw;
    svms_[c]->predict(x, raw, cv::ml::StatModel::RAW_OUTPUT);
    scored.emplace_back(-sign_[c] * raw.at<float>(0), static_cast<uint32_t>(c));
  }
  k = std::min(k, scored.size());
  std::partial_sort(scored.begin(), scored.begin() + static_cast<long>(k), scored.end());
  std::vector<uint32_t> out;
  for (size_t i = 0; i < k; ++i) out.push_back(cell_nodes_[scored[i].second]);
  return out;
}

}  // namespace emloc::localizer
