# emloc::sensing
