# emloc::eval_cli -- the evaluation tool's subcommands (no DDS), and emloc_eval.
# Each subcommand: eval_<name>.cc here, one row in eval_cli.cc.
emloc_add_library(eval_cli
  SOURCES eval_cli.cc eval_util.cc
  PUBLIC_LIBS emloc::core)

add_executable(emloc_eval emloc_eval_main.cc)
target_link_libraries(emloc_eval PRIVATE emloc::eval_cli)
emloc_set_warnings(emloc_eval)

# pdr: PDR calibration and evaluation (issue 5).
target_sources(emloc_eval_cli PRIVATE eval_pdr.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::odometry)
emloc_add_test(eval/eval_pdr_test SOURCES eval_pdr_test.cc LIBS emloc::eval_cli)

# ranking: radio-only graph node ranking per WiFi scan (issue 4).
target_sources(emloc_eval_cli PRIVATE eval_ranking.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::sidechannel)
emloc_add_test(eval/eval_ranking_test SOURCES eval_ranking_test.cc LIBS emloc::eval_cli)

# mapping: image-only map building against Middlebury ground truth (issue 3).
target_sources(emloc_eval_cli PRIVATE eval_mapping.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::mapping)
emloc_add_test(eval/eval_mapping_test SOURCES eval_mapping_test.cc LIBS emloc::eval_cli emloc::core)
