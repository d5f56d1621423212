#pragma once

// Test helper (not installed): two DeviceMaps hold the same filter graph, frame and options,
// e.g. a map loaded from its file and the same map read another way.

#include <cmath>

#include <gtest/gtest.h>

#include "emloc/localizer/device_localizer.h"

namespace emloc::localizer {

// Node ids, positions (within `position_tolerance` m), neighbours, fingerprints (WiFi variances
// within `variance_tolerance` relative: a map file stores the standard deviation as a float),
// heights, floor frame and fingerprint options; not the map id or the description.
inline void ExpectSameDeviceMap(const DeviceMap& a, const DeviceMap& b, double position_tolerance = 1e-9,
                                double variance_tolerance = 0.0) {
  ASSERT_EQ(a.graph.NumNodes(), b.graph.NumNodes());
  for (uint32_t i = 0; i < a.graph.NumNodes(); ++i) {
    EXPECT_EQ(a.graph.MapNodeId(i), b.graph.MapNodeId(i));
    EXPECT_LT((a.graph.Position(i) - b.graph.Position(i)).norm(), position_tolerance) << i;
    EXPECT_EQ(a.graph.Neighbours(i), b.graph.Neighbours(i)) << i;
    EXPECT_EQ(a.graph.Magnetic(i), b.graph.Magnetic(i)) << i;
    const auto& wa = a.graph.Wifi(i).aps;
    const auto& wb = b.graph.Wifi(i).aps;
    ASSERT_EQ(wa.size(), wb.size()) << i;
    for (size_t k = 0; k < wa.size(); ++k) {
      EXPECT_EQ(wa[k].bssid, wb[k].bssid);
      EXPECT_EQ(wa[k].mean_dbm, wb[k].mean_dbm);
      EXPECT_NEAR(wa[k].variance_db2, wb[k].variance_db2, variance_tolerance * std::abs(wa[k].variance_db2)) << i;
      EXPECT_EQ(wa[k].count, wb[k].count);
    }
  }
  EXPECT_EQ(a.node_height_m, b.node_height_m);
  EXPECT_LT((a.frame.floor_from_world_rotation - b.frame.floor_from_world_rotation).norm(), 1e-12);
  EXPECT_EQ(a.frame.metres_per_unit, b.frame.metres_per_unit);
  EXPECT_EQ(a.neutral_missing_fingerprint, b.neutral_missing_fingerprint);
  EXPECT_EQ(a.wifi.has_value(), b.wifi.has_value());
  if (a.wifi && b.wifi) {
    EXPECT_EQ(a.wifi->max_staleness_ns, b.wifi->max_staleness_ns);
    EXPECT_EQ(a.wifi->min_variance_db2, b.wifi->min_variance_db2);
    EXPECT_EQ(a.wifi->min_rssi_dbm, b.wifi->min_rssi_dbm);
  }
  EXPECT_EQ(a.magnetic.has_value(), b.magnetic.has_value());
  if (a.magnetic && b.magnetic) {
    EXPECT_EQ(a.magnetic->length, b.magnetic->length);
    EXPECT_EQ(a.magnetic->spacing, b.magnetic->spacing);
    EXPECT_EQ(a.magnetic->min_samples, b.magnetic->min_samples);
    EXPECT_EQ(a.magnetic->subtract_mean, b.magnetic->subtract_mean);
  }
  EXPECT_EQ(a.kind, b.kind);
}

}  // namespace emloc::localizer
