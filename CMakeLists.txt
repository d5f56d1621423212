cmake_minimum_required(VERSION 3.22)
project(emloc VERSION 0.1.0 LANGUAGES C CXX)

# EM-LOC: efficient multi-modal 6-DoF localisation. Layers (nothing points upward):
#   emloc::core  (Eigen, Protobuf)                      -- no DDS
#   emloc::<algorithm libraries>, mapping               -- no DDS
#   emloc::msg + emloc::runtime (Cyclone DDS)
#   components/<name>/<name>_component.cc
#   tools/ (emloc_eval, emloc_map, emloc_launch, emloc_dds_peer): thin mains in build/bin

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

# Every executable lands in build/bin, libraries in build/lib.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

option(EMLOC_BUILD_TESTS "Build the gtest suites" ON)
option(EMLOC_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
# libFuzzer binaries of tests/fuzz (build-fuzz/bin/fuzz_<name>); needs clang. scripts/fuzz.sh
# configures such a build. The corpus replays run in every build with tests.
option(EMLOC_FUZZ "Build the libFuzzer targets of tests/fuzz (clang only)" OFF)
if(EMLOC_FUZZ AND NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "EMLOC_FUZZ=ON needs clang with libFuzzer, e.g. -DCMAKE_CXX_COMPILER=clang++-14 "
                      "-DCMAKE_C_COMPILER=clang-14 (scripts/fuzz.sh)")
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Protobuf REQUIRED)
find_package(ZLIB REQUIRED)
find_package(CycloneDDS REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(Threads REQUIRED)

if(EMLOC_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
endif()
if(EMLOC_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()

include(GNUInstallDirs)
# Installed executables find the installed libemloc_runtime.so next to them.
set(CMAKE_INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")

# The include root of the build tree: build/include/emloc/<module> links to the module's folder,
# so sources include "emloc/<module>/x.h" exactly as a user of the installed headers does.
set(EMLOC_INCLUDE_ROOT ${PROJECT_BINARY_DIR}/include)
file(MAKE_DIRECTORY ${EMLOC_INCLUDE_ROOT}/emloc)
foreach(_module core http runtime sidechannel odometry localizer matcher simulation sensing monitor server replay)
  file(CREATE_LINK ${PROJECT_SOURCE_DIR}/components/${_module} ${EMLOC_INCLUDE_ROOT}/emloc/${_module}
       SYMBOLIC)
endforeach()
file(CREATE_LINK ${PROJECT_SOURCE_DIR}/mapping ${EMLOC_INCLUDE_ROOT}/emloc/mapping SYMBOLIC)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(EmlocHelpers)

# Debug info goes to a .dwo file beside each object (-gsplit-dwarf) instead of being copied into
# every executable, and what stays in a linked program (line tables, the index GCC adds for
# split DWARF) is zlib-compressed: about 100 test programs link the static libraries, and with
# the debug info inside each of them the build tree took 6 GB, more than a CI machine had free
# (measured on eval_policy_test: 205 MB, 114 MB split, 19 MB split and compressed; its link
# 10.5 s -> 2.7 s; the whole build tree 6.0 GB -> 1.6 GB). gdb and llvm-symbolizer read the
# .dwo files from the build tree; binutils' addr2line 2.40 does not resolve split DWARF 5 (use
# `gdb -batch -ex "info line *ADDR" PROGRAM`). Installed programs carry no full debug info.
# Sanitizer builds keep their debug info inline, for the sanitizers' symbolizer.
option(EMLOC_SPLIT_DWARF "Compile with -gsplit-dwarf and compress linked debug info (GCC or clang; not with EMLOC_SANITIZE)" ON)
if(EMLOC_SPLIT_DWARF AND NOT EMLOC_SANITIZE AND NOT EMLOC_FUZZ AND
   CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  add_compile_options($<$<CONFIG:RelWithDebInfo,Debug>:-gsplit-dwarf>)
  add_link_options($<$<CONFIG:RelWithDebInfo,Debug>:LINKER:--compress-debug-sections=zlib>)
endif()

# Where the shared real data sets live (tests skip themselves when absent).
set(EMLOC_SHARED_DATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared/data" CACHE PATH
    "Directory of the shared real data sets (ilc/, corridor/, middlebury/)")

add_subdirectory(idl)
add_subdirectory(components)
add_subdirectory(mapping)
add_subdirectory(tools)
if(EMLOC_BUILD_TESTS)
  add_subdirectory(tests)
elseif(EMLOC_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

# find_package(emloc CONFIG): every exported library as emloc::<module> (cmake/emlocConfig.cmake.in).
include(CMakePackageConfigHelpers)
configure_package_config_file(cmake/emlocConfig.cmake.in ${PROJECT_BINARY_DIR}/emlocConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/emloc)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/emlocConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(EXPORT emlocTargets NAMESPACE emloc:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/emloc
  COMPONENT dev)
install(FILES ${PROJECT_BINARY_DIR}/emlocConfig.cmake ${PROJECT_BINARY_DIR}/emlocConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/emloc COMPONENT dev)

# Debian packages (cd build && cpack -G DEB): after every install rule.
include(EmlocPackaging)
