# Algorithm libraries (no DDS), then the runtime, then the folders that add
# components (odometry: pdr, localizer: localizer) (emloc_add_component comes with the runtime); emloc_launch last,
# linking every component registered above.
add_subdirectory(core)
add_subdirectory(sidechannel)
add_subdirectory(matcher)
add_subdirectory(runtime)
add_subdirectory(odometry)
add_subdirectory(localizer)
add_subdirectory(simulation)
add_subdirectory(sensing)
add_subdirectory(monitor)
include(simulation/component.cmake)
add_subdirectory(eval)
add_subdirectory(server)

emloc_add_launcher()
