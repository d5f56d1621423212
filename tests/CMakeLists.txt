# Shared test main (fixed seed, data locations) and the integration tests.
add_library(emloc_gtest_main STATIC testing/gtest_main.cc)
add_library(emloc::gtest_main ALIAS emloc_gtest_main)
target_include_directories(emloc_gtest_main PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(emloc_gtest_main PUBLIC GTest::gtest)
emloc_set_warnings(emloc_gtest_main)
