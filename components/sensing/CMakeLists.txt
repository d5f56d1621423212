# emloc::sensing -- sensor traces and their readers (no DDS), and the
# components that publish them (sensor_replay) or watch them (sensor_monitor).
emloc_add_library(sensing
  SOURCES sensor_trace.cc ilc_reader.cc trace_format.cc trace_player.cc
  PUBLIC_LIBS Eigen3::Eigen
  PRIVATE_LIBS ZLIB::ZLIB)

emloc_add_test(sensing/ilc_reader_test SOURCES ilc_reader_test.cc LIBS emloc::sensing ZLIB::ZLIB)
emloc_add_test(sensing/trace_format_test SOURCES trace_format_test.cc LIBS emloc::sensing LABELS unit)
emloc_add_test(sensing/trace_player_test SOURCES trace_player_test.cc LIBS emloc::sensing)

emloc_add_component(sensor_replay SOURCES sensor_replay_component.cc LIBS emloc::sensing)
emloc_add_component(sensor_monitor SOURCES sensor_monitor_component.cc LIBS emloc::sensing)
