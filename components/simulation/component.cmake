# The sensor_sim component (DDS): included from components/CMakeLists.txt after the runtime,
# since emloc_add_component comes with it; the library above stays DDS-free.
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
emloc_add_component(sensor_sim SOURCES ${CMAKE_CURRENT_LIST_DIR}/sensor_sim_component.cc
  LIBS emloc::simulation emloc::sensing emloc::core)
# Over real DDS (domain 41): the component in-process, readers in the test.
emloc_add_test(simulation/sensor_sim_component_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/sensor_sim_component_test.cc
  LIBS emloc_component_sensor_sim emloc::simulation emloc::runtime ${OpenCV_LIBS} LABELS dds TIMEOUT 120)
if(TARGET simulation_sensor_sim_component_test)
  target_include_directories(simulation_sensor_sim_component_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()
