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

# visual: the pose matcher on real images, k = 1 / exhaustive / negatives / COLMAP (issue 6).
target_sources(emloc_eval_cli PRIVATE eval_visual.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::matcher emloc::mapping)
emloc_add_test(eval/eval_visual_test SOURCES eval_visual_test.cc LIBS emloc::eval_cli)
# End-to-end on 11 real templeRing views with the colmap binary (map build + COLMAP registration).
emloc_add_test(eval/eval_visual_colmap_test SOURCES eval_visual_colmap_test.cc
  LIBS emloc::eval_cli LABELS colmap TIMEOUT 600)
if(TARGET eval_eval_visual_colmap_test)
  add_dependencies(eval_eval_visual_colmap_test emloc_map)
endif()
