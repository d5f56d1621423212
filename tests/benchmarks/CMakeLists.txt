# Google Benchmark programs (speed is reported, never asserted). Built only
# with EMLOC_BUILD_BENCHMARKS (find_package(benchmark) is at the top level).
if(NOT EMLOC_BUILD_BENCHMARKS)
  return()
endif()

# DDS publish -> receive round trip over loopback, 1 KiB payload, state QoS.
# Compare with ddsperf in the same run: tests/benchmarks/dds_latency_vs_ddsperf.sh
add_executable(emloc_dds_latency_benchmark dds_latency_benchmark.cc)
target_link_libraries(emloc_dds_latency_benchmark PRIVATE emloc::runtime emloc::test_support benchmark::benchmark)
emloc_set_warnings(emloc_dds_latency_benchmark)
# The cross-process variant spawns build/bin/emloc_dds_peer as the echo side.
add_dependencies(emloc_dds_latency_benchmark emloc_dds_peer)
