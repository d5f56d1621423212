# Typed DDS topics, compiled by Cyclone DDS's idlc into C type support, built once
# into emloc::msg. Consumers include the generated headers by file name
# ("emloc.h", "sensor_msgs.h", ...).
idlc_generate(TARGET emloc_msg_idl
  FILES
    builtin_interfaces.idl
    std_msgs.idl
    geometry_msgs.idl
    sensor_msgs.idl
    nav_msgs.idl
    emloc.idl
  INCLUDES ${CMAKE_CURRENT_SOURCE_DIR}
  WARNINGS no-implicit-extensibility)

# idlc_generate makes an INTERFACE library that would compile the generated
# sources into every consumer; compile them once instead.
get_target_property(_emloc_msg_sources emloc_msg_idl INTERFACE_SOURCES)
add_library(emloc_msg STATIC ${_emloc_msg_sources})
add_library(emloc::msg ALIAS emloc_msg)
add_dependencies(emloc_msg emloc_msg_idl_generate)
target_include_directories(emloc_msg PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(emloc_msg PUBLIC CycloneDDS::ddsc)
# Generated code, so no warnings; but instrumented in a sanitizer build like the code using it.
emloc_set_sanitizers(emloc_msg)
