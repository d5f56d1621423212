# DDS wrappers: target_sources(emloc_runtime PRIVATE ...) and their tests
