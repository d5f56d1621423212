# emloc::map_cli (the `emloc_map` command line as a tested library) and the emloc_map executable.
# The COLMAP driver, stereo, graph builder and pose graph join this folder as their own libraries.
find_package(SQLite3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs imgproc calib3d)

# COLMAP import, driver and the graph builder (no DDS).
emloc_add_library(mapping
  SOURCES colmap_model.cc colmap_database.cc colmap_driver.cc graph_builder.cc
          mapping_pipeline.cc dense_stereo.cc visibility.cc model_merger.cc
  PUBLIC_LIBS emloc::core ${OpenCV_LIBS}
  PRIVATE_LIBS SQLite::SQLite3)
# dense_stereo.h exposes cv::Mat (depth maps).
target_include_directories(emloc_mapping SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

emloc_add_library(map_cli
  SOURCES map_cli.cc
  PUBLIC_LIBS emloc::core
  PRIVATE_LIBS emloc::mapping emloc::simulation)

add_executable(emloc_map emloc_map_main.cc)
target_link_libraries(emloc_map PRIVATE emloc::map_cli)
emloc_set_warnings(emloc_map)

emloc_add_test(mapping/map_cli_test SOURCES map_cli_test.cc LIBS emloc::map_cli LABELS unit)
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
emloc_add_test(mapping/colmap_driver_test SOURCES colmap_driver_test.cc LIBS emloc::mapping
  LABELS unit)
# Runs the real colmap binary on 8 templeRing views (about 40 s on 2 cores): in the default run.
emloc_add_test(mapping/mapping_build_test SOURCES mapping_build_test.cc
  LIBS emloc::mapping emloc::map_cli SQLite::SQLite3 LABELS colmap TIMEOUT 600)
# Two COLMAP sub-models of 19 templeRing views joined by the merger (real colmap, about a minute).
emloc_add_test(mapping/model_merger_colmap_test SOURCES model_merger_colmap_test.cc
  LIBS emloc::mapping emloc::eval_cli LABELS colmap TIMEOUT 600)
if(TARGET mapping_mapping_build_test)
  add_dependencies(mapping_mapping_build_test emloc_map)
endif()
