# emloc::monitor: the live view's documents (live_view.h: map geometry in the floor frame, the
# state and map JSON, the page; no DDS). The localization_monitor component: live poses and a
# localisation summary (rate, error against ground truth, matcher stage times, latency) for the
# demo and the load test, and the live view over emloc::http. Watches only.
emloc_add_library(monitor INSTALL SOURCES live_view.cc live_view_page.cc PUBLIC_LIBS emloc::core)

emloc_add_component(localization_monitor SOURCES localization_monitor_component.cc
  LIBS emloc::core emloc::monitor emloc::http emloc::map_client)

emloc_add_test(monitor/live_view_test SOURCES live_view_test.cc LIBS emloc::monitor LABELS unit)
emloc_add_test(monitor/localization_monitor_test SOURCES localization_monitor_test.cc
  LIBS emloc::runtime emloc_component_localization_monitor emloc_component_map_server LABELS dds)
