# Fuzz targets for every input EM-LOC reads from outside (README.md). Each <name>_fuzz.cc defines
# LLVMFuzzerTestOneInput and is built twice:
#  - with tests (any compiler): fuzz/<name>_replay (label unit) runs replay_main.cc over
#    corpus/<name> and regressions/<name>; a crash or an escaping exception fails it;
#  - with EMLOC_FUZZ=ON (clang): the libFuzzer binary bin/fuzz_<name> (scripts/fuzz.sh).

# emloc_add_fuzz_target(<name> LIBS ...)
function(emloc_add_fuzz_target name)
  cmake_parse_arguments(ARG "" "" "LIBS" ${ARGN})
  set(dirs ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name} ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${name})
  emloc_add_test(fuzz/${name}_replay SOURCES replay_main.cc ${name}_fuzz.cc LIBS ${ARG_LIBS}
    NO_GTEST_MAIN ARGS ${dirs} LABELS unit TIMEOUT 120)
  if(EMLOC_FUZZ)
    add_executable(fuzz_${name} ${name}_fuzz.cc)
    target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer,address,undefined
      -fno-sanitize-recover=undefined)
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_libraries(fuzz_${name} PRIVATE ${ARG_LIBS})
    target_include_directories(fuzz_${name} PRIVATE ${PROJECT_SOURCE_DIR})
    emloc_set_warnings(fuzz_${name})
    set_property(GLOBAL APPEND PROPERTY EMLOC_FUZZ_BINARIES fuzz_${name})
  endif()
endfunction()

emloc_add_fuzz_target(map LIBS emloc::core)
emloc_add_fuzz_target(launch_config LIBS emloc::runtime)
emloc_add_fuzz_target(dds_sample LIBS emloc::runtime)
emloc_add_fuzz_target(ilc LIBS emloc::sensing)
emloc_add_fuzz_target(emtrace LIBS emloc::sensing)
emloc_add_fuzz_target(image LIBS emloc::matcher)
emloc_add_fuzz_target(feature_cache LIBS emloc::matcher)
emloc_add_fuzz_target(colmap_model LIBS emloc::mapping)
emloc_add_fuzz_target(colmap_database LIBS emloc::mapping)

if(EMLOC_FUZZ)
  get_property(binaries GLOBAL PROPERTY EMLOC_FUZZ_BINARIES)
  add_custom_target(emloc_fuzz_all DEPENDS ${binaries})
endif()

# Writes the generated seeds (synthetic map and shard, CDR samples, .emtrace, images, COLMAP
# model and database) into a corpus folder: `ninja -C build emloc_fuzz_seeds &&
# build/bin/tests/emloc_fuzz_seeds tests/fuzz/corpus` (README.md). Not part of `all`.
if(EMLOC_BUILD_TESTS)
  find_package(SQLite3 REQUIRED)
  add_executable(emloc_fuzz_seeds EXCLUDE_FROM_ALL make_seeds.cc)
  set_target_properties(emloc_fuzz_seeds PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin/tests)
  target_link_libraries(emloc_fuzz_seeds PRIVATE emloc::core emloc::sensing emloc::mapping
    emloc::runtime emloc::matcher SQLite::SQLite3 ZLIB::ZLIB)
  target_include_directories(emloc_fuzz_seeds PRIVATE ${PROJECT_SOURCE_DIR})
  emloc_set_warnings(emloc_fuzz_seeds)
endif()
