# Debian packages with CPack (`cd build && cpack -G DEB`). One
# package per install component:
#   libemloc-runtime  usr/lib/libemloc_runtime.so (the one shared library)
#   libemloc-dev      the static libraries, include/emloc/<module>/, the IDL, the CMake package
#   emloc-tools       emloc_map, emloc_eval, emloc_launch
#   emloc-data        share/emloc: launch configs, the bundled sample and the demo (emloc_demo)
# Shared-library dependencies come from dpkg-shlibdeps; the -dev package depends on the Debian
# -dev packages the exported targets name (cmake/emlocConfig.cmake.in).

# Executables and the shared library are stripped by CPACK_STRIP_FILES; the static libraries keep
# their symbols and lose only their debug sections (strip --strip-debug), when stripping is asked
# for (`cmake --install --strip`, CPack).
# Runs after every library's install rule (CMP0082: install rules in declaration order).
install(CODE "set(_emloc_libdir \"${CMAKE_INSTALL_LIBDIR}\")" COMPONENT dev)
install(CODE [[
  if(CMAKE_INSTALL_DO_STRIP)
    file(GLOB _emloc_archives "$ENV{DESTDIR}${CMAKE_INSTALL_PREFIX}/${_emloc_libdir}/libemloc_*.a")
    foreach(_a ${_emloc_archives})
      execute_process(COMMAND strip --strip-debug "${_a}" RESULT_VARIABLE _rc)
      if(NOT _rc EQUAL 0)
        message(FATAL_ERROR "strip --strip-debug ${_a} failed")
      endif()
    endforeach()
  endif()
]] COMPONENT dev)

# The data package: the launch configs, the bundled sample and the demo, laid out as in the source
# tree (share/emloc/{launch_configs,data/sample}), so the configs' relative paths hold.
install(DIRECTORY ${PROJECT_SOURCE_DIR}/launch_configs DESTINATION ${CMAKE_INSTALL_DATADIR}/emloc
  COMPONENT data)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/data/sample DESTINATION ${CMAKE_INSTALL_DATADIR}/emloc/data
  COMPONENT data)
install(PROGRAMS ${PROJECT_SOURCE_DIR}/scripts/demo.sh DESTINATION ${CMAKE_INSTALL_BINDIR}
  RENAME emloc_demo COMPONENT data)

set(CPACK_PACKAGE_NAME emloc)
set(CPACK_PACKAGE_VENDOR "EM-LOC")
set(CPACK_PACKAGE_CONTACT "EM-LOC developers <dev@emloc>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "Efficient multi-modal 6-DoF localisation")
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_STRIP_FILES ON)
set(CPACK_GENERATOR DEB)
set(CPACK_DEB_COMPONENT_INSTALL ON)
set(CPACK_COMPONENTS_ALL libs dev tools data)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_COMPRESSION_TYPE gzip)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
# libemloc_runtime.so is found in this build (it is in libemloc-runtime, not yet installed).
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS_PRIVATE_DIRS ${CMAKE_LIBRARY_OUTPUT_DIRECTORY})
set(_emloc_runtime_dep "libemloc-runtime (= ${PROJECT_VERSION})")

set(CPACK_DEBIAN_LIBS_PACKAGE_NAME libemloc-runtime)
set(CPACK_COMPONENT_LIBS_DESCRIPTION "EM-LOC runtime library (components over Cyclone DDS)")

set(CPACK_DEBIAN_DEV_PACKAGE_NAME libemloc-dev)
set(CPACK_COMPONENT_DEV_DESCRIPTION
  "EM-LOC development files: static libraries, headers (include/emloc), IDL, CMake package (find_package(emloc))")
set(CPACK_DEBIAN_DEV_PACKAGE_DEPENDS
  "${_emloc_runtime_dep}, libeigen3-dev, nlohmann-json3-dev, libprotobuf-dev, zlib1g-dev, libsqlite3-dev, libceres-dev, libopencv-dev, cyclonedds-dev, libyaml-cpp-dev")
set(CPACK_DEBIAN_DEV_PACKAGE_SECTION libdevel)

set(CPACK_DEBIAN_TOOLS_PACKAGE_NAME emloc-tools)
set(CPACK_COMPONENT_TOOLS_DESCRIPTION "EM-LOC tools: emloc_map (map files, COLMAP mapping), emloc_eval, emloc_launch")
# emloc_map build runs the colmap binary.
set(CPACK_DEBIAN_TOOLS_PACKAGE_DEPENDS "${_emloc_runtime_dep}, colmap")

set(CPACK_DEBIAN_DATA_PACKAGE_NAME emloc-data)
set(CPACK_COMPONENT_DATA_DESCRIPTION "EM-LOC launch configs, bundled sample data and the demo (emloc_demo)")
set(CPACK_DEBIAN_DATA_PACKAGE_DEPENDS "emloc-tools (= ${PROJECT_VERSION})")
set(CPACK_DEBIAN_DATA_PACKAGE_ARCHITECTURE all)
set(CPACK_DEBIAN_DATA_PACKAGE_SHLIBDEPS OFF)

include(CPack)
