# emloc::core: geometry, time, camera models, sensor traces, the map model and the map file I/O.
# Depends on Eigen, nlohmann-json, Protobuf (through emloc::map_proto) and zlib; never on Cyclone DDS.
emloc_add_library(core INSTALL PRIVATE_HEADERS map_proto_convert.h
  SOURCES
    camera.cc
    file_util.cc
    format.cc
    geometry.cc
    horizontal_frame.cc
    json.cc
    map.cc
    map_format.cc
    map_io.cc
    map_proto_convert.cc
    sensor_trace.cc
    statistics.cc
    synthetic_map.cc
  PUBLIC_LIBS Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE_LIBS emloc::map_proto ZLIB::ZLIB)

emloc_add_test(core/geometry_test SOURCES geometry_test.cc LIBS emloc::core LABELS unit)
emloc_add_test(core/horizontal_frame_test SOURCES horizontal_frame_test.cc LIBS emloc::core LABELS unit)
emloc_add_test(core/camera_test SOURCES camera_test.cc LIBS emloc::core LABELS unit)
emloc_add_test(core/map_test SOURCES map_test.cc LIBS emloc::core LABELS unit)
emloc_add_test(core/file_util_test SOURCES file_util_test.cc LIBS emloc::core LABELS unit)
emloc_add_test(core/map_io_test SOURCES map_io_test.cc
  LIBS emloc::core emloc::map_proto LABELS unit)
emloc_add_test(core/map_io_large_test SOURCES map_io_large_test.cc
  LIBS emloc::core LABELS slow TIMEOUT 900)

# Map I/O throughput (Google Benchmark): build/bin/emloc_map_io_benchmark.
if(EMLOC_BUILD_BENCHMARKS)
  add_executable(emloc_map_io_benchmark map_io_benchmark.cc)
  target_link_libraries(emloc_map_io_benchmark PRIVATE emloc::core benchmark::benchmark)
  emloc_set_warnings(emloc_map_io_benchmark)
endif()
emloc_add_test(core/json_test SOURCES json_test.cc LIBS emloc::core LABELS unit)
emloc_add_test(core/statistics_test SOURCES statistics_test.cc LIBS emloc::core LABELS unit)
