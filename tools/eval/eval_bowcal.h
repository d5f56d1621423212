#pragma once

// emloc_eval bowcal: calibrates the image side channel's FAB-MAP-style likelihood
// (components/sidechannel/bow.h) on an ordered image sequence (a walk).
//
// Frames are the images of the folder sorted by name; frame index = position in that order. Map
// frames are the indices divisible by N (one node each), queries the indices = N/2 mod N (for
// N = 2 the odd frames, halfway between two map frames). Ground truth is index proximity: a
// query's true place is every map frame within +-R frames. The vocabulary is k-means over the
// SIFT descriptors of M map frames spread evenly over the walk (matcher::ExtractFeatures: OpenCV
// SIFT in COLMAP's RootSIFT byte convention). The fit: a grid over pd x pf x T maximising the mean
// over queries of log sum_{i true} p(L_i | Z) (the normalised likelihood's log-probability of the
// true place, new-place prior fixed at the FabMapOptions default: every query is a revisit, so
// fitting p_new would only drive it to 0). Reports the fitted values, top-1 / top-5 hit rates
// (a true place among the first 1 / 5 nodes by likelihood) for the fit and for the compiled
// defaults, a two-fold check (fit on one half of the walk's queries, score the other half),
// chance, and the time per query (word assignment, scoring; SIFT separately).

#include <filesystem>
#include <ostream>
#include <string>

namespace CLI {
class App;
}

namespace emloc::eval {

struct BowcalEvalOptions {
  std::filesystem::path images;      // the frames (jpg, png, ...); walking order = name order
  std::filesystem::path json;        // where the results are written (JSON; also printed on stdout)
  std::filesystem::path save_vocab;  // also write the vocabulary here (empty: don't)
  int every = 2;                     // map frame stride N, in [2, 1000]
  int vocab_size = 256;              // visual words K, in [2, 4096]
  int vocab_frames = 25;             // map frames the vocabulary is trained on, spread evenly
  int max_features = 500;            // SIFT features per image at most
  int image_size = 480;              // longer image side for SIFT (pixels), in [32, 8192]
  int radius = 2;                    // ground-truth radius R in frames, in [0, 1000]
  long max_frames = 0;               // use only the first C frames (0: all; else >= 2)

  bool Check(std::string* error) const;
};

void BindBowcalEvalOptions(CLI::App& app, BowcalEvalOptions& options);

// Writes the JSON report (keys data, images, frames, ..., score_ms_per_query_median) to
// options.json and `out`; progress on `err`. Throws std::runtime_error for an unreadable folder or
// image, too few frames, or a failed vocabulary or write.
int RunBowcalEval(const BowcalEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
