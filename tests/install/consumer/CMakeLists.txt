# A project outside the EM-LOC tree that uses the installed package, as a robotics team's own node
# would: find_package(emloc) and one library target. Built by tests/install/install_test.sh against
# a scratch install prefix (CMAKE_PREFIX_PATH).
cmake_minimum_required(VERSION 3.22)
project(emloc_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(emloc 0.1 CONFIG REQUIRED)

add_executable(localize_one_walk localize_one_walk.cc)
target_link_libraries(localize_one_walk PRIVATE emloc::localizer emloc::sensing)
