# emloc::server: the pose matcher's request service (MatchService, FairRequestQueue; no DDS) and
# the DDS components map_server, pose_matcher and camera (issue 7), thin adapters over
# components/core map_io and components/matcher.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)

emloc_add_library(server
  SOURCES match_service.cc
  PUBLIC_LIBS emloc::matcher)

emloc_add_component(map_server SOURCES map_server_component.cc LIBS emloc::core)
emloc_add_component(pose_matcher SOURCES pose_matcher_component.cc LIBS emloc::server)
emloc_add_component(camera SOURCES camera_component.cc LIBS ${OpenCV_LIBS})
target_include_directories(emloc_component_camera SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

emloc_add_test(server/match_service_test SOURCES match_service_test.cc LIBS emloc::server LABELS unit)
