# emloc_dds_peer: the helper process of the cross-process DDS tests and the latency benchmark.
add_executable(emloc_dds_peer dds_peer_main.cc)
target_link_libraries(emloc_dds_peer PRIVATE emloc::runtime emloc::tool_common)
emloc_set_warnings(emloc_dds_peer)
