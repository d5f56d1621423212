#include "emloc/server/request_split.h"

#include <algorithm>
#include <cmath>

#include "emloc/core/hash.h"

namespace emloc::server {
namespace {

uint64_t Fnv1a(const std::string& a, const std::string& b) {
  const char separator = '\0';  // "ab" + "c" differs from "a" + "bc"
  return core::Fnv1a64(b, core::Fnv1a64(&separator, 1, core::Fnv1a64(a)));
}

uint64_t SplitMix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

}  // namespace

double RendezvousScore(const std::string& device_id, const MatcherShare& matcher) {
  const uint64_t h = SplitMix64(Fnv1a(device_id, matcher.id));
  // The top 53 bits as a double in (0, 1): never 0, never 1.
  const double u = (static_cast<double>(h >> 11) + 0.5) / 9007199254740992.0;
  return -static_cast<double>(std::max<uint32_t>(matcher.weight, 1)) / std::log(u);
}

RequestSplit::RequestSplit(std::vector<MatcherShare> matchers) : matchers_(std::move(matchers)) {
  std::stable_sort(matchers_.begin(), matchers_.end(),
                   [](const MatcherShare& a, const MatcherShare& b) { return a.id < b.id; });
  matchers_.erase(std::unique(matchers_.begin(), matchers_.end(),
                              [](const MatcherShare& a, const MatcherShare& b) { return a.id == b.id; }),
                  matchers_.end());
  for (MatcherShare& m : matchers_) m.weight = std::max<uint32_t>(m.weight, 1);
}

std::string RequestSplit::OwnerOf(const std::string& device_id, const std::string& map_id) const {
  auto serves = [&map_id](const MatcherShare& m) { return map_id.empty() || m.map_id == map_id; };
  const bool any_serves = std::any_of(matchers_.begin(), matchers_.end(), serves);
  const MatcherShare* best = nullptr;
  double best_score = 0.0;
  for (const MatcherShare& m : matchers_) {
    if (any_serves && !serves(m)) continue;
    const double score = RendezvousScore(device_id, m);
    // Ties (practically impossible) go to the smaller id: matchers_ is sorted.
    if (best == nullptr || score > best_score) {
      best = &m;
      best_score = score;
    }
  }
  return best == nullptr ? std::string() : best->id;
}

bool RequestSplit::SameAs(const RequestSplit& other) const {
  if (matchers_.size() != other.matchers_.size()) return false;
  for (size_t i = 0; i < matchers_.size(); ++i) {
    const MatcherShare& a = matchers_[i];
    const MatcherShare& b = other.matchers_[i];
    if (a.id != b.id || a.map_id != b.map_id || a.weight != b.weight) return false;
  }
  return true;
}

}  // namespace emloc::server
