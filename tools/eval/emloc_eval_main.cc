// emloc_eval: see tools/eval/eval_cli.h.
#include <iostream>

#include "tools/eval/eval_cli.h"

int main(int argc, char** argv) { return emloc::eval::RunEvalCli(argc, argv, std::cout, std::cerr); }
