# Libraries first (core has no DDS), then the runtime, then the components;
# emloc_launch last, linking every component registered above.
add_subdirectory(core)
add_subdirectory(runtime)
add_subdirectory(sensing)

emloc_add_launcher()
