# Libraries first (core has no DDS), then the runtime, then the components.
add_subdirectory(core)
add_subdirectory(runtime)
add_subdirectory(sensing)
