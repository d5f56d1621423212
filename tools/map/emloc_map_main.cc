// emloc_map: inspect and create EM-LOC map files (see tools/map/map_cli.h).

#include <csignal>
#include <iostream>

#include "tools/map/map_cli.h"

int main(int argc, char** argv) {
  // Past a file-size limit (ulimit -f) a write fails with EFBIG instead of killing the process,
  // so the map writer reports it and removes its temporary file (the old map stays).
  std::signal(SIGXFSZ, SIG_IGN);
  return emloc::mapping::RunMapCli(argc, argv, std::cout, std::cerr);
}
