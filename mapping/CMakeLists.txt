# emloc::mapping and emloc_map
