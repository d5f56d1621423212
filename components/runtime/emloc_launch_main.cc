// emloc_launch: runs a launch config's components (components/runtime/launcher.h).
// The components are linked in as object libraries (emloc_add_launcher()).

#include "components/runtime/launcher.h"

int main(int argc, char** argv) { return emloc::runtime::LaunchMain(argc, argv); }
