# emloc::sidechannel (no DDS) -- the ILC floor protocol, WiFi and magnetic fingerprints and
# likelihoods (Clark et al., Sec. Measurement), the image bag of words with its FAB-MAP-style
# likelihood (no OpenCV: k-means with Eigen), the radio-only graph, static WiFi k-NN (the
# baseline), and a robust 2D pose graph
# (switchable constraints, Ceres kept private).
find_package(Ceres REQUIRED)

emloc_add_library(sidechannel INSTALL
  SOURCES floor_protocol.cc wifi.cc magnetic.cc radio_graph.cc ranking.cc pose_graph.cc
          colocation.cc bow.cc wifi_knn.cc
  PUBLIC_LIBS emloc::core Eigen3::Eigen
  PRIVATE_LIBS Ceres::ceres)

emloc_add_test(sidechannel/floor_protocol_test SOURCES floor_protocol_test.cc LIBS emloc::sidechannel)
emloc_add_test(sidechannel/wifi_test SOURCES wifi_test.cc LIBS emloc::sidechannel)
emloc_add_test(sidechannel/wifi_knn_test SOURCES wifi_knn_test.cc LIBS emloc::sidechannel LABELS unit)
emloc_add_test(sidechannel/magnetic_test SOURCES magnetic_test.cc LIBS emloc::sidechannel)
emloc_add_test(sidechannel/radio_graph_test SOURCES radio_graph_test.cc LIBS emloc::sidechannel emloc::sensing)
# Includes a run on a few real site1/F3 paths (skipped without ../shared/data; ~3 s).
emloc_add_test(sidechannel/ranking_test SOURCES ranking_test.cc LIBS emloc::sidechannel emloc::sensing)
emloc_add_test(sidechannel/colocation_test SOURCES colocation_test.cc LIBS emloc::sidechannel)
# Synthetic cases plus a run on real corridor frames (SIFT through emloc::matcher, test only;
# skipped without ../shared/data; ~5 s).
emloc_add_test(sidechannel/bow_test SOURCES bow_test.cc LIBS emloc::sidechannel emloc::matcher)
emloc_add_test(sidechannel/pose_graph_test SOURCES pose_graph_test.cc LIBS emloc::sidechannel LABELS unit)

# Likelihood of one query against 10,000 nodes (WiFi, magnetic, image); reported, never asserted.
if(EMLOC_BUILD_BENCHMARKS)
  add_executable(emloc_sidechannel_benchmark ${PROJECT_SOURCE_DIR}/tests/benchmarks/sidechannel_benchmark.cc)
  target_link_libraries(emloc_sidechannel_benchmark PRIVATE emloc::sidechannel benchmark::benchmark)
  emloc_set_warnings(emloc_sidechannel_benchmark)
endif()
