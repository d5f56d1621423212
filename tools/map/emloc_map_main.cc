// emloc_map: inspect and create EM-LOC map files (see tools/map/map_cli.h).

#include <iostream>

#include "tools/map/map_cli.h"

int main(int argc, char** argv) {
  return emloc::mapping::RunMapCli(argc, argv, std::cout, std::cerr);
}
