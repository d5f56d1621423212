# emloc::matcher: query images (guarded decoding), SIFT query features in COLMAP's descriptor
# convention, per-node FLANN matching with an LRU cache, PnP RANSAC + refinement + covariance, and
# the node-selection baselines (issue 6). OpenCV (features2d, flann, calib3d), Eigen; no DDS.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d flann calib3d)

emloc_add_library(matcher INSTALL
  SOURCES feature_cache.cc features.cc image_input.cc localize.cc node_matcher.cc pose_estimator.cc
  PUBLIC_LIBS emloc::core ${OpenCV_LIBS})
target_include_directories(emloc_matcher SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

emloc_add_test(matcher/image_input_test SOURCES image_input_test.cc LIBS emloc::matcher LABELS unit)
emloc_add_test(matcher/feature_cache_test SOURCES feature_cache_test.cc LIBS emloc::matcher LABELS unit)
emloc_add_test(matcher/pose_estimator_test SOURCES pose_estimator_test.cc LIBS emloc::matcher
  LABELS unit)
emloc_add_test(matcher/node_matcher_test SOURCES node_matcher_test.cc LIBS emloc::matcher
  LABELS unit)
emloc_add_test(matcher/features_memory_test SOURCES features_memory_test.cc LIBS emloc::matcher LABELS unit)
# Runs the real colmap binary on 2 templeRing views (a few seconds) and reads its database.
emloc_add_test(matcher/features_test SOURCES features_test.cc LIBS emloc::matcher emloc::mapping
  LABELS colmap TIMEOUT 300)
