# emloc::http: a small HTTP/1.1 server on POSIX sockets for local status pages (the monitor's
# live view). No DDS, no third-party dependency.
emloc_add_library(http INSTALL SOURCES http_server.cc)
find_package(Threads REQUIRED)
target_link_libraries(emloc_http PUBLIC Threads::Threads)

emloc_add_test(http/http_server_test SOURCES http_server_test.cc LIBS emloc::http LABELS unit)
