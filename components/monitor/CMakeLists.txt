# The localization_monitor component: live poses and a localisation summary
# (rate, error against ground truth, matcher stage times, latency) for the demo
# and the load test. Watches only; no algorithm library of its own.
emloc_add_component(localization_monitor SOURCES localization_monitor_component.cc LIBS emloc::core)

emloc_add_test(monitor/localization_monitor_test SOURCES localization_monitor_test.cc
  LIBS emloc::runtime emloc_component_localization_monitor LABELS dds)
