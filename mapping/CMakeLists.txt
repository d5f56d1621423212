# emloc::mapping (no DDS): the COLMAP driver and model/database import, dense stereo, visibility,
# the model merger, the graph builder, reference poses, the build pipeline, the metric scale
# of a session from its odometry or PDR steps (session_scale.h, over emloc::odometry) and the
# session's measured WiFi and magnetic fingerprints (session_fingerprints.h, over
# emloc::sidechannel), and a recorded session as build input (session_build.h, reading its trace
# with emloc::sensing). The emloc_map command line over it is in tools/map.
find_package(SQLite3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs imgproc calib3d)

# COLMAP import, driver and the graph builder (no DDS).
emloc_add_library(mapping INSTALL
  SOURCES colmap_model.cc colmap_database.cc colmap_driver.cc graph_builder.cc
          mapping_pipeline.cc dense_stereo.cc visibility.cc model_merger.cc
          reference_poses.cc map_from_model.cc camera_checks.cc session_scale.cc
          session_fingerprints.cc session_build.cc
  PUBLIC_LIBS emloc::core emloc::odometry emloc::sidechannel ${OpenCV_LIBS}
  PRIVATE_LIBS SQLite::SQLite3 emloc::sensing)
# dense_stereo.h exposes cv::Mat (depth maps).
target_include_directories(emloc_mapping SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

emloc_add_test(mapping/colmap_model_test SOURCES colmap_model_test.cc LIBS emloc::mapping
  LABELS unit)
emloc_add_test(mapping/graph_builder_test SOURCES graph_builder_test.cc LIBS emloc::mapping
  LABELS unit)
emloc_add_test(mapping/dense_stereo_test SOURCES dense_stereo_test.cc
  LIBS emloc::mapping emloc::map_cli LABELS unit)
emloc_add_test(mapping/visibility_test SOURCES visibility_test.cc LIBS emloc::mapping
  LABELS unit)
emloc_add_test(mapping/colmap_database_test SOURCES colmap_database_test.cc
  LIBS emloc::mapping SQLite::SQLite3 LABELS unit)
emloc_add_test(mapping/model_merger_test SOURCES model_merger_test.cc
  LIBS emloc::mapping SQLite::SQLite3 LABELS unit)
# Camera self-checks on synthetic walks, the bundled corridor reference model and (when present)
# the shared 500-frame reference model.
emloc_add_test(mapping/camera_checks_test SOURCES camera_checks_test.cc LIBS emloc::mapping
  LABELS unit)
# The pipeline's check stage through a fake colmap binary (no COLMAP run).
emloc_add_test(mapping/mapping_pipeline_test SOURCES mapping_pipeline_test.cc
  LIBS emloc::mapping SQLite::SQLite3 LABELS unit)
emloc_add_test(mapping/colmap_driver_test SOURCES colmap_driver_test.cc LIBS emloc::mapping
  LABELS unit)
# Two COLMAP sub-models of 19 templeRing views joined by the merger (real colmap, about a minute).
emloc_add_test(mapping/model_merger_colmap_test SOURCES model_merger_colmap_test.cc
  LIBS emloc::mapping LABELS colmap TIMEOUT 600)
# The session scale fit on synthetic sessions, and on SIMULATED robot and walking sessions along the
# bundled corridor map's cameras (and the shared 500-frame reference when present).
emloc_add_test(mapping/session_scale_test SOURCES session_scale_test.cc
  LIBS emloc::mapping emloc::odometry emloc::simulation emloc::sensing LABELS unit)
# Session fingerprints on synthetic walks, and the placement of SIMULATED robot scans along the
# bundled corridor map's cameras (and the shared 500-frame reference when present).
emloc_add_test(mapping/session_fingerprints_test SOURCES session_fingerprints_test.cc
  LIBS emloc::mapping emloc::simulation emloc::sidechannel LABELS unit)
# A recorded session as build input (no COLMAP): its folder, the scale from its odometry, its
# scans as measured fingerprints.
emloc_add_test(mapping/session_build_test SOURCES session_build_test.cc LIBS emloc::mapping emloc::sensing
  LABELS unit)
