#pragma once

// How several pose matchers share one deployment's requests without a broker: every matcher
// receives every MatchRequest (one DDS topic) and answers only the devices it owns. Ownership is
// weighted rendezvous hashing (highest random weight) of the device id over the live matchers
// that serve the request's map, so every matcher that sees the same set of live matchers picks
// the same owner, a device stays with its matcher while that one lives (its requests are served
// in order, its node indices stay in that matcher's cache), and when a matcher leaves or joins
// only the devices it owned or gains move. The set of live matchers comes from DDS
// (MatcherPresence, components/server/README.md); this part has no DDS.
//
// Threading: a RequestSplit is a plain value; OwnerOf is const.

#include <cstdint>
#include <string>
#include <vector>

namespace emloc::server {

struct MatcherShare {
  std::string id;      // unique per matcher process (MatcherPresence.matcher_id)
  std::string map_id;  // the map it serves
  uint32_t weight = 1; // its worker threads: a matcher with twice the workers gets twice the devices
};

class RequestSplit {
 public:
  // `matchers` in any order; duplicates of an id keep the first. Weights of 0 count as 1.
  explicit RequestSplit(std::vector<MatcherShare> matchers = {});

  // The id of the matcher that answers `device_id`'s requests for `map_id`: the highest score
  // among the matchers serving that map (any map when map_id is empty). When no matcher serves
  // the map, among all of them, so that exactly one answers "not this map". Empty when there are
  // no matchers.
  std::string OwnerOf(const std::string& device_id, const std::string& map_id) const;

  const std::vector<MatcherShare>& matchers() const { return matchers_; }

  // The same matchers (ids, maps and weights), in any order.
  bool SameAs(const RequestSplit& other) const;

 private:
  std::vector<MatcherShare> matchers_;  // sorted by id
};

// The weighted rendezvous score of `device_id` on `matcher` (exposed for tests): -weight / ln(u)
// with u in (0, 1) from a 64-bit FNV-1a hash of the two ids, mixed (splitmix64). The same on every
// machine and compiler.
double RendezvousScore(const std::string& device_id, const MatcherShare& matcher);

}  // namespace emloc::server
