#pragma once

// Baseline A3 (Clark et al., after Travi-Navi): an SVM over side-channel features, trained on the
// map's own traces, ranks the map's nodes. OpenCV ml::SVM (RBF kernel).
//
// Features of one WiFi scan: the RSSI of the `max_aps` APs most often seen in the training scans,
// mapped to [0, 1] by (rssi - missing) / (max_rssi - missing), 0 when the AP is not heard.
// Classes: the map is cut into square cells of `cell_size_m`; each training scan (a WiFi scan of
// a mapping trace, at its ground-truth position) is labelled with its cell, and cells with fewer
// than `min_samples_per_cell` scans are dropped. One-vs-rest: one two-class SVM per cell, whose
// decision value ranks the cells; a cell stands for the map node nearest to the centroid of its
// training scans, so the top-k cells give k proposed nodes. Each SVM weighs its positive class
// by (negatives / positives), so the imbalance of one cell against all does not dominate. (Travi-Navi classifies with one
// multi-class SVM; one-vs-rest keeps a score per cell, which ranking needs.)

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "emloc/localizer/localizer.h"
#include "emloc/sidechannel/wifi.h"

namespace cv::ml {
class SVM;
}

namespace emloc::localizer {

struct SvmRankingOptions {
  double cell_size_m = 5.0;         // class = square cell of this side
  int min_samples_per_cell = 3;     // sparser cells are not classes
  int max_aps = 150;                // feature length (most frequent APs of the training scans)
  double missing_rssi_dbm = -100.0; // feature 0
  double max_rssi_dbm = -30.0;      // feature 1
  double c = 10.0;                  // SVM soft-margin constant
  double gamma = 0.05;              // RBF kernel width (features in [0, 1])
  bool Check(std::string* error) const;
};

struct SvmTrainingSample {
  sidechannel::WifiFingerprint wifi;     // one scan's fingerprint
  Eigen::Vector2d position_m = Eigen::Vector2d::Zero();  // ground truth, map frame
};

class SvmRanking {
 public:
  // Trains on `samples` (empty fingerprints are skipped). Throws std::invalid_argument on invalid
  // options, non-finite data, or fewer than two cells with enough samples.
  SvmRanking(const LocalizerMap& map, const std::vector<SvmTrainingSample>& samples,
             const SvmRankingOptions& options);
  ~SvmRanking();
  SvmRanking(const SvmRanking&) = delete;
  SvmRanking& operator=(const SvmRanking&) = delete;

  size_t NumCells() const { return cell_nodes_.size(); }
  // Nodes of the k best cells, best first; empty without WiFi (the features are WiFi only).
  std::vector<uint32_t> Rank(const SideChannelObservation& observation, size_t k) const;

 private:
  std::vector<float> Features(const sidechannel::WifiFingerprint& fp) const;

  SvmRankingOptions options_;
  std::vector<uint64_t> feature_bssids_;  // sorted
  std::vector<int> feature_index_;        // parallel to feature_bssids_
  std::vector<uint32_t> cell_nodes_;      // representative node per class
  std::vector<std::shared_ptr<cv::ml::SVM>> svms_;
  std::vector<float> sign_;               // +1 / -1: orientation of each SVM's raw output
};

}  // namespace emloc::localizer
