# emloc::map_proto: the map file schema (emloc_map.proto), generated into the build tree so it is
# included as "idl/map/emloc_map.pb.h". The chunk framing around these messages lives in
# components/core/map_io.h; the layout is documented in idl/map/README.md.
add_library(emloc_map_proto emloc_map.proto)
add_library(emloc::map_proto ALIAS emloc_map_proto)
# Generated next to this folder's build dir (build/idl/map/emloc_map.pb.{h,cc}).
protobuf_generate(
  TARGET emloc_map_proto
  LANGUAGE cpp
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
target_include_directories(emloc_map_proto PUBLIC $<BUILD_INTERFACE:${PROJECT_BINARY_DIR}>)
target_link_libraries(emloc_map_proto PUBLIC protobuf::libprotobuf)
# Installed only because the static emloc::core links it; its header is private to core.
emloc_install_library(emloc_map_proto map_proto)
install(FILES emloc_map.proto DESTINATION ${CMAKE_INSTALL_DATADIR}/emloc/idl/map COMPONENT dev)
# Generated code, so no warnings; but instrumented in a sanitizer build like the code using it.
emloc_set_sanitizers(emloc_map_proto)
