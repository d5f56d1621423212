# Algorithm libraries (no DDS), then the runtime, then the folders that add
# components (odometry: pdr, localizer: localizer; emloc_add_component comes with the runtime).
# emloc_launch, which links every component, is made in tools/launch.
add_subdirectory(core)
add_subdirectory(http)
add_subdirectory(sidechannel)
add_subdirectory(matcher)
add_subdirectory(runtime)
add_subdirectory(odometry)
add_subdirectory(localizer)
add_subdirectory(simulation)
add_subdirectory(sensing)
add_subdirectory(monitor)
include(simulation/component.cmake)
add_subdirectory(server)
add_subdirectory(replay)

