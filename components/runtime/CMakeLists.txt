# emloc::runtime
