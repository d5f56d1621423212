# emloc::sensing -- readers, writers and the player of sensor traces (core/sensor_trace.h; no DDS),
# the session folder a recorder writes, and the components that publish traces (sensor_replay,
# camera), record them (sensor_recorder) or watch them (sensor_monitor).
emloc_add_library(sensing INSTALL
  SOURCES compressed_input.cc ilc_reader.cc session_writer.cc trace_format.cc trace_player.cc
  PUBLIC_LIBS emloc::core Eigen3::Eigen
  PRIVATE_LIBS ZLIB::ZLIB)

emloc_add_test(sensing/ilc_reader_test SOURCES ilc_reader_test.cc LIBS emloc::sensing ZLIB::ZLIB)
emloc_add_test(sensing/trace_format_test SOURCES trace_format_test.cc LIBS emloc::sensing ZLIB::ZLIB LABELS unit)
emloc_add_test(sensing/trace_player_test SOURCES trace_player_test.cc LIBS emloc::sensing)
emloc_add_test(sensing/session_writer_test SOURCES session_writer_test.cc LIBS emloc::sensing LABELS unit)

emloc_add_component(sensor_replay SOURCES sensor_replay_component.cc LIBS emloc::sensing)
emloc_add_component(sensor_monitor SOURCES sensor_monitor_component.cc LIBS emloc::sensing)
emloc_add_component(sensor_recorder SOURCES sensor_recorder_component.cc LIBS emloc::sensing)
# A camera (V4L2 device, video file or image folder) publishing sensor_msgs/CompressedImage.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
emloc_add_component(camera SOURCES camera_component.cc LIBS ${OpenCV_LIBS})
target_include_directories(emloc_component_camera SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
