# Helpers shared by every module's CMakeLists.txt.

# EMLOC_SANITIZE: sanitizers for every project target (compile and link), empty by default.
# "address,undefined" (ASan + UBSan, UBSan reports abort) or "thread" (TSan); any list of
# address / undefined / thread / leak, but thread goes with neither address nor leak.
# scripts/setup.sh test-asan / test-tsan configure build-asan/ and build-tsan/ with it.
set(EMLOC_SANITIZE "" CACHE STRING "Sanitizers for project targets: address,undefined or thread")
if(EMLOC_SANITIZE)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    message(FATAL_ERROR "EMLOC_SANITIZE needs GCC or clang, not ${CMAKE_CXX_COMPILER_ID}")
  endif()
  string(REPLACE "," ";" _emloc_sanitizers "${EMLOC_SANITIZE}")
  foreach(s IN LISTS _emloc_sanitizers)
    if(NOT s MATCHES "^(address|undefined|thread|leak)$")
      message(FATAL_ERROR "EMLOC_SANITIZE: unknown sanitizer '${s}' (address, undefined, thread, leak)")
    endif()
  endforeach()
  if("thread" IN_LIST _emloc_sanitizers AND ("address" IN_LIST _emloc_sanitizers OR
                                             "leak" IN_LIST _emloc_sanitizers))
    message(FATAL_ERROR "EMLOC_SANITIZE=${EMLOC_SANITIZE}: thread excludes address and leak")
  endif()
  if(EMLOC_FUZZ AND "thread" IN_LIST _emloc_sanitizers)
    message(FATAL_ERROR "EMLOC_FUZZ builds with address,undefined; it cannot take EMLOC_SANITIZE=thread")
  endif()
  set(EMLOC_SANITIZE_FLAGS -fsanitize=${EMLOC_SANITIZE} -fno-omit-frame-pointer)
  if("undefined" IN_LIST _emloc_sanitizers)
    # A UBSan report is a failure, not a line in a log nobody reads.
    list(APPEND EMLOC_SANITIZE_FLAGS -fno-sanitize-recover=undefined)
  endif()
  message(STATUS "EMLOC_SANITIZE=${EMLOC_SANITIZE}: ${EMLOC_SANITIZE_FLAGS}")
endif()

# The EMLOC_SANITIZE flags on one target: compile options, and link options where the target
# links (executables, shared and module libraries; a static or object library's code reaches
# the sanitizer runtime through the executable it ends up in). Called by emloc_set_warnings,
# and directly for the generated-code libraries (idl/msg, idl/map), which get no warnings.
function(emloc_set_sanitizers target)
  if(NOT EMLOC_SANITIZE)
    return()
  endif()
  target_compile_options(${target} PRIVATE ${EMLOC_SANITIZE_FLAGS})
  get_target_property(type ${target} TYPE)
  if(type MATCHES "EXECUTABLE|SHARED_LIBRARY|MODULE_LIBRARY")
    target_link_options(${target} PRIVATE -fsanitize=${EMLOC_SANITIZE})
  endif()
endfunction()

# Warnings (and the EMLOC_SANITIZE flags) for project targets only (never global).
function(emloc_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra)
  emloc_set_sanitizers(${target})
endfunction()

# emloc_add_library(<module> SOURCES ... [PUBLIC_LIBS ...] [PRIVATE_LIBS ...] [SHARED]
#                   [INSTALL] [PRIVATE_HEADERS ...])
# Creates emloc_<module> with the alias emloc::<module>. Headers are included as
# "emloc/<module>/x.h": in the build tree through build/include/emloc/<module>, a link to the
# module's folder (top-level CMakeLists.txt), installed under include/emloc/<module>/.
# INSTALL: the library is part of the installed package (exported as emloc::<module> in
# emlocTargets) and the folder's headers are installed, except *_testing.h, *_test_util.h and the
# PRIVATE_HEADERS (file names of headers only the library's own sources include). Libraries
# without INSTALL (the tools' command-line libraries) also see the source root, for "tools/...".
function(emloc_add_library module)
  cmake_parse_arguments(ARG "SHARED;INSTALL" "" "SOURCES;PUBLIC_LIBS;PRIVATE_LIBS;PRIVATE_HEADERS" ${ARGN})
  if(ARG_SHARED)
    add_library(emloc_${module} SHARED ${ARG_SOURCES})
  else()
    add_library(emloc_${module} ${ARG_SOURCES})
  endif()
  add_library(emloc::${module} ALIAS emloc_${module})
  target_include_directories(emloc_${module} PUBLIC
    $<BUILD_INTERFACE:${EMLOC_INCLUDE_ROOT}>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  if(NOT ARG_INSTALL)
    target_include_directories(emloc_${module} PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
  endif()
  target_link_libraries(emloc_${module} PUBLIC ${ARG_PUBLIC_LIBS} PRIVATE ${ARG_PRIVATE_LIBS})
  emloc_set_warnings(emloc_${module})
  if(ARG_INSTALL)
    emloc_install_library(emloc_${module} ${module})
    emloc_install_headers(${CMAKE_CURRENT_SOURCE_DIR} ${ARG_PRIVATE_HEADERS})
  endif()
endfunction()

# emloc_install_library(<target> <export name>): installs a library into the dev package and
# exports it as emloc::<export name>.
function(emloc_install_library target export_name)
  set_target_properties(${target} PROPERTIES EXPORT_NAME ${export_name})
  install(TARGETS ${target} EXPORT emlocTargets
    ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT dev
    LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT libs
    RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT libs)
endfunction()

# emloc_install_headers(<folder> [private header file names...]): the folder's public headers to
# include/emloc/<folder name>/ (once per folder; two libraries may share one).
function(emloc_install_headers folder)
  get_filename_component(module ${folder} NAME)
  get_property(done GLOBAL PROPERTY EMLOC_HEADERS_INSTALLED_${module})
  if(done)
    return()
  endif()
  set_property(GLOBAL PROPERTY EMLOC_HEADERS_INSTALLED_${module} TRUE)
  set(excludes PATTERN "*_testing.h" EXCLUDE PATTERN "*_test_util.h" EXCLUDE)
  foreach(h ${ARGN})
    list(APPEND excludes PATTERN "${h}" EXCLUDE)
  endforeach()
  install(DIRECTORY ${folder}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/emloc/${module} COMPONENT dev
    FILES_MATCHING PATTERN "*.h" ${excludes})
endfunction()

# DDS tests talk over loopback only (no multicast, no other interface).
set(EMLOC_TEST_CYCLONEDDS_URI "file://${PROJECT_SOURCE_DIR}/launch_configs/cyclonedds_loopback.xml"
    CACHE STRING "CYCLONEDDS_URI for the tests")

# emloc_add_test(<module/name> SOURCES ... [LIBS ...] [LABELS ...] [TIMEOUT s]
#                [NO_GTEST_MAIN] [ARGS ...])
# One gtest executable per *_test.cc, linked with the shared test main (fixed seed),
# registered with ctest as <module/name> and the given labels (default: unit).
# NO_GTEST_MAIN: the sources bring their own main (the fuzz replays, tests/fuzz); ARGS are
# passed to the executable.
function(emloc_add_test name)
  if(NOT EMLOC_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(ARG "NO_GTEST_MAIN" "TIMEOUT" "SOURCES;LIBS;LABELS;ARGS" ${ARGN})
  string(REPLACE "/" "_" exe ${name})
  add_executable(${exe} ${ARG_SOURCES})
  set_target_properties(${exe} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin/tests)
  # Tests include "tests/...", "tools/..." beside the libraries' "emloc/<module>/...".
  target_include_directories(${exe} PRIVATE ${PROJECT_SOURCE_DIR})
  if(ARG_NO_GTEST_MAIN)
    target_link_libraries(${exe} PRIVATE ${ARG_LIBS})
  else()
    target_link_libraries(${exe} PRIVATE ${ARG_LIBS} emloc::gtest_main)
  endif()
  emloc_set_warnings(${exe})
  if(NOT ARG_LABELS)
    set(ARG_LABELS unit)
  endif()
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 300)
  endif()
  add_test(NAME ${name} COMMAND ${exe} ${ARG_ARGS})
  # Skipped when every case that ran was skipped (tests/testing/gtest_main.cc prints the marker).
  set_tests_properties(${name} PROPERTIES LABELS "${ARG_LABELS}" TIMEOUT ${ARG_TIMEOUT}
    SKIP_REGULAR_EXPRESSION "EMLOC_ALL_SKIPPED"
    ENVIRONMENT "EMLOC_SHARED_DATA=${EMLOC_SHARED_DATA_DIR};EMLOC_SOURCE_DIR=${PROJECT_SOURCE_DIR};EMLOC_BIN_DIR=${CMAKE_BINARY_DIR}/bin;CYCLONEDDS_URI=${EMLOC_TEST_CYCLONEDDS_URI}")
endfunction()
