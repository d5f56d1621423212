# Component base, lifecycle, parameters, registry, launch config and launcher
# (all in emloc_runtime), the test components `ping` / `pong`, emloc_launch, and
# their tests.
#
# Components register themselves from a static initialiser
# (EMLOC_REGISTER_COMPONENT at the bottom of their .cc). A linker drops
# unreferenced objects of a static library, and with them the registration, so
# every component is built as an OBJECT library whose objects are linked whole
# into emloc_launch:
#
#   emloc_add_component(<name> SOURCES <files>... [LIBS <libs>...])
#     Builds the OBJECT library emloc_component_<name> from SOURCES (linked to
#     emloc::runtime and LIBS) and appends it to the global property
#     EMLOC_COMPONENT_TARGETS. <name> names the target only; the registered
#     type names are the ones given to EMLOC_REGISTER_COMPONENT. Call it from
#     the component's folder, e.g. components/localizer/CMakeLists.txt:
#       emloc_add_component(localizer SOURCES localizer_component.cc LIBS emloc::localizer)
#
#   emloc_add_launcher()
#     Creates build/bin/emloc_launch (tools/launch/emloc_launch_main.cc over
#     emloc::launch_cli), linking every target in EMLOC_COMPONENT_TARGETS. It
#     runs by itself at the end of the top-level CMakeLists.txt, after every
#     folder that adds components; calling it earlier would miss the later ones.

target_sources(emloc_runtime PRIVATE
  ${CMAKE_CURRENT_LIST_DIR}/lifecycle.cc
  ${CMAKE_CURRENT_LIST_DIR}/parameters.cc
  ${CMAKE_CURRENT_LIST_DIR}/component.cc
  ${CMAKE_CURRENT_LIST_DIR}/registry.cc
  ${CMAKE_CURRENT_LIST_DIR}/launch_config.cc
  ${CMAKE_CURRENT_LIST_DIR}/launcher.cc)

function(emloc_add_component name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  if(NOT ARG_SOURCES)
    message(FATAL_ERROR "emloc_add_component(${name}): SOURCES is required")
  endif()
  set(target emloc_component_${name})
  add_library(${target} OBJECT ${ARG_SOURCES})
  target_link_libraries(${target} PUBLIC emloc::runtime ${ARG_LIBS})
  emloc_set_warnings(${target})
  set_property(GLOBAL APPEND PROPERTY EMLOC_COMPONENT_TARGETS ${target})
endfunction()


function(emloc_add_launcher)
  if(TARGET emloc_launch)
    return()
  endif()
  get_property(components GLOBAL PROPERTY EMLOC_COMPONENT_TARGETS)
  add_executable(emloc_launch ${PROJECT_SOURCE_DIR}/tools/launch/emloc_launch_main.cc)
  # Linking an OBJECT library directly puts all its objects into the executable,
  # so the static registrations survive.
  target_link_libraries(emloc_launch PRIVATE emloc::launch_cli ${components})
  emloc_set_warnings(emloc_launch)
  install(TARGETS emloc_launch RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT tools)
  # The launch test runs build/bin/emloc_launch.
  if(TARGET runtime_launch_test)
    add_dependencies(runtime_launch_test emloc_launch)
  endif()
  list(LENGTH components count)
  message(STATUS "emloc_launch: ${count} component target(s): ${components}")
endfunction()

# Fallback when emloc_add_launcher() is not called explicitly.
cmake_language(DEFER DIRECTORY ${PROJECT_SOURCE_DIR} CALL emloc_add_launcher)

# The test components `ping` and `pong` (launch_configs/ping_pong*.yaml).
emloc_add_component(runtime_test_components SOURCES ${CMAKE_CURRENT_LIST_DIR}/test_components.cc)

emloc_add_test(runtime/lifecycle_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/lifecycle_test.cc
  LIBS emloc::runtime LABELS unit)
emloc_add_test(runtime/parameters_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/parameters_test.cc
  LIBS emloc::runtime LABELS unit)
emloc_add_test(runtime/launch_config_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/launch_config_test.cc
  LIBS emloc::runtime LABELS unit)
emloc_add_test(runtime/component_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/component_test.cc
  LIBS emloc::runtime LABELS unit)
emloc_add_test(runtime/launch_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/launch_test.cc
  LIBS emloc::runtime LABELS dds TIMEOUT 180)
