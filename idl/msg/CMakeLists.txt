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
target_include_directories(emloc_msg PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/emloc/msg>)
target_link_libraries(emloc_msg PUBLIC CycloneDDS::ddsc)
# Installed: the library, the generated C headers (included by file name, as here) and the IDL
# itself, for other DDS participants that speak these topics.
emloc_install_library(emloc_msg msg)
install(DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/emloc/msg
  COMPONENT dev FILES_MATCHING PATTERN "*.h" PATTERN "CMakeFiles" EXCLUDE)
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/ DESTINATION ${CMAKE_INSTALL_DATADIR}/emloc/idl
  COMPONENT dev FILES_MATCHING PATTERN "*.idl")
# Generated code, so no warnings; but instrumented in a sanitizer build like the code using it.
emloc_set_sanitizers(emloc_msg)
