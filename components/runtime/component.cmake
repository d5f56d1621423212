# Component base and launcher: target_sources(emloc_runtime PRIVATE ...) and tests
