# emloc::server: the pose matcher's request service (MatchService, FairRequestQueue; no DDS) and
# the DDS components map_server and pose_matcher, thin adapters over components/core map_io and
# components/matcher. The camera component is in components/sensing.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)

emloc_add_library(server INSTALL
  SOURCES match_service.cc request_split.cc shard_node_source.cc
  PUBLIC_LIBS emloc::matcher)

# The device side of map_server (reads a served map file over DDS): links DDS through the runtime.
emloc_add_library(map_client INSTALL SOURCES map_client.cc PUBLIC_LIBS emloc::runtime PRIVATE_LIBS emloc::core)

emloc_add_component(map_server SOURCES map_server_component.cc LIBS emloc::core)
emloc_add_component(pose_matcher SOURCES pose_matcher_component.cc LIBS emloc::server)

emloc_add_test(server/match_service_test SOURCES match_service_test.cc LIBS emloc::server LABELS unit)
emloc_add_test(server/request_split_test SOURCES request_split_test.cc LIBS emloc::server LABELS unit)
# Over real DDS with a synthetic map (no request succeeds: random descriptors); links the three
# components' objects so they register in the test process too.
emloc_add_test(server/server_components_test SOURCES server_components_test.cc
  LIBS emloc::server emloc::runtime emloc_component_map_server emloc_component_pose_matcher
       emloc_component_camera ${OpenCV_LIBS}
  LABELS dds TIMEOUT 240)
if(TARGET server_server_components_test)
  target_include_directories(server_server_components_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  # ASan build only: the camera case that opens index 97 makes OpenCV probe libgphoto2, whose
  # usb1 port library leaks (tests/sanitizers/lsan.supp). That library has no frame pointers and
  # is unloaded before the leak check, so only the slow unwinder records the libgphoto2_port
  # frames the suppressions name.
  if(EMLOC_SANITIZE MATCHES "(^|,)address(,|$)")
    set_property(TEST server/server_components_test APPEND PROPERTY
      ENVIRONMENT_MODIFICATION "ASAN_OPTIONS=string_append::fast_unwind_on_malloc=0")
  endif()
endif()
# RemoteMapFile against the map_server component over real DDS: the bundled corridor map, seeks,
# refused versions, a server restart mid-read, a 10^5-node synthetic map.
emloc_add_test(server/map_client_test SOURCES map_client_test.cc
  LIBS emloc::map_client emloc::server emloc::localizer emloc::core emloc_component_map_server LABELS dds TIMEOUT 240)
# Builds a map of 7 bundled templeRing views with the real colmap binary (about a minute on 2
# cores), then localises the held-out view through the pose_matcher over DDS.
emloc_add_test(server/pose_matcher_colmap_test SOURCES pose_matcher_colmap_test.cc
  LIBS emloc::server emloc::runtime emloc_component_pose_matcher ${OpenCV_LIBS}
  LABELS colmap TIMEOUT 600)
if(TARGET server_pose_matcher_colmap_test)
  target_include_directories(server_pose_matcher_colmap_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  add_dependencies(server_pose_matcher_colmap_test emloc_map)
endif()
