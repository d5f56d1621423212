# Algorithm libraries (no DDS), then the runtime, then the folders that add
# components (emloc_add_component comes with the runtime); emloc_launch last,
# linking every component registered above.
add_subdirectory(core)
add_subdirectory(sidechannel)
add_subdirectory(matcher)
add_subdirectory(odometry)
add_subdirectory(localizer)
add_subdirectory(simulation)
add_subdirectory(runtime)
add_subdirectory(sensing)
include(simulation/component.cmake)
add_subdirectory(eval)

emloc_add_launcher()
