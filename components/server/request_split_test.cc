// RequestSplit: the same owner for the same set of matchers whatever the order, shares in
// proportion to the weights, minimal movement when a matcher leaves or joins, map filtering.

#include "emloc/server/request_split.h"

#include <gtest/gtest.h>

#include <map>
#include <string>
#include <vector>

namespace emloc::server {
namespace {

std::vector<std::string> Devices(int n) {
  std::vector<std::string> devices;
  for (int i = 0; i < n; ++i) devices.push_back("device" + std::to_string(i));
  return devices;
}

std::map<std::string, int> Shares(const RequestSplit& split, const std::vector<std::string>& devices,
                                  const std::string& map_id = "") {
  std::map<std::string, int> shares;
  for (const std::string& d : devices) ++shares[split.OwnerOf(d, map_id)];
  return shares;
}

TEST(RequestSplitTest, NoMatchersNoOwnerOneMatcherOwnsEverything) {
  EXPECT_EQ(RequestSplit().OwnerOf("phone1", ""), "");
  const RequestSplit one({{"m1", "corridor", 1}});
  for (const std::string& d : Devices(50)) EXPECT_EQ(one.OwnerOf(d, "corridor"), "m1");
}

TEST(RequestSplitTest, TheOwnerDoesNotDependOnTheOrderOfTheMatchers) {
  const RequestSplit a({{"m1", "c", 1}, {"m2", "c", 2}, {"m3", "c", 1}});
  const RequestSplit b({{"m3", "c", 1}, {"m1", "c", 1}, {"m2", "c", 2}, {"m1", "c", 1}});
  EXPECT_TRUE(a.SameAs(b));
  EXPECT_EQ(a.matchers().size(), 3u);
  for (const std::string& d : Devices(200)) EXPECT_EQ(a.OwnerOf(d, "c"), b.OwnerOf(d, "c")) << d;
}

TEST(RequestSplitTest, SharesFollowTheWeights) {
  const std::vector<std::string> devices = Devices(4000);
  std::map<std::string, int> equal = Shares(RequestSplit({{"a", "c", 1}, {"b", "c", 1}}), devices);
  EXPECT_NEAR(equal["a"], 2000, 150);
  EXPECT_NEAR(equal["b"], 2000, 150);
  std::map<std::string, int> weighted = Shares(RequestSplit({{"a", "c", 1}, {"b", "c", 3}}), devices);
  EXPECT_NEAR(weighted["a"], 1000, 120);
  EXPECT_NEAR(weighted["b"], 3000, 120);
  // Eight devices, as the load test runs them, over two equal matchers: both get some.
  std::map<std::string, int> eight = Shares(RequestSplit({{"a", "c", 1}, {"b", "c", 1}}), Devices(8));
  EXPECT_EQ(eight.size(), 2u);
}

TEST(RequestSplitTest, OnlyTheDevicesOfALeavingMatcherMove) {
  const std::vector<std::string> devices = Devices(1000);
  const RequestSplit three({{"a", "c", 1}, {"b", "c", 1}, {"x", "c", 1}});
  const RequestSplit two({{"a", "c", 1}, {"b", "c", 1}});
  int moved = 0;
  for (const std::string& d : devices) {
    const std::string before = three.OwnerOf(d, "c");
    const std::string after = two.OwnerOf(d, "c");
    if (before != "x") {
      EXPECT_EQ(before, after) << d;
    } else {
      ++moved;
      EXPECT_NE(after, "x");
    }
  }
  EXPECT_NEAR(moved, 333, 60);  // about a third: x's share, and nothing else
}

TEST(RequestSplitTest, RequestsGoToTheMatchersOfTheirMap) {
  const RequestSplit split({{"a", "floor1", 1}, {"b", "floor2", 1}, {"c", "floor2", 1}});
  for (const std::string& d : Devices(100)) {
    EXPECT_EQ(split.OwnerOf(d, "floor1"), "a");
    EXPECT_NE(split.OwnerOf(d, "floor2"), "a");
    // A map nobody serves: still exactly one owner, among all (it answers "not this map").
    EXPECT_FALSE(split.OwnerOf(d, "floor9").empty());
  }
  // Empty map_id (any map): all three share.
  EXPECT_EQ(Shares(split, Devices(300)).size(), 3u);
}

TEST(RequestSplitTest, ScoresAreFixedAcrossBuilds) {
  // The split must agree between matchers built by different compilers on different machines:
  // the score is a function of the two ids alone (FNV-1a + splitmix64), checked against values
  // computed from that definition by an independent implementation (Python integers).
  const double s = RendezvousScore("robot1", {"m1", "c", 1});
  EXPECT_NEAR(s, 7.4995086571532035, 1e-12);
  EXPECT_NEAR(RendezvousScore("phone1", {"pose_matcher@a:1", "c", 1}), 0.28144655386484385, 1e-12);
  EXPECT_EQ(s, RendezvousScore("robot1", {"m1", "other map", 1}));  // the map is not hashed
  EXPECT_DOUBLE_EQ(RendezvousScore("robot1", {"m1", "c", 2}), 2.0 * s);
  EXPECT_NE(s, RendezvousScore("robot", {"1m1", "c", 1}));  // "robot1"+"m1" != "robot"+"1m1"
}

}  // namespace
}  // namespace emloc::server
