# emloc::core
