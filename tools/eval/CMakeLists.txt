# emloc::eval_cli -- the evaluation tool's subcommands (no DDS), and emloc_eval.
# Each subcommand: eval_<name>.h (its options struct, Bind and Run) and eval_<name>.cc here, and
# one row in eval_cli.cc.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)

emloc_add_library(eval_cli
  SOURCES eval_cli.cc eval_floor.cc eval_plot.cc
  PUBLIC_LIBS emloc::core emloc::sensing emloc::tool_common
  PRIVATE_LIBS ${OpenCV_LIBS})
target_include_directories(emloc_eval_cli SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

add_executable(emloc_eval emloc_eval_main.cc)
target_link_libraries(emloc_eval PRIVATE emloc::eval_cli)
emloc_set_warnings(emloc_eval)
install(TARGETS emloc_eval RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT tools)

emloc_add_test(eval/eval_cli_test SOURCES eval_cli_test.cc LIBS emloc::eval_cli LABELS unit)
emloc_add_test(eval/eval_plot_test SOURCES eval_plot_test.cc LIBS emloc::eval_cli LABELS unit)

# pdr: PDR calibration and evaluation on real ILC walks.
target_sources(emloc_eval_cli PRIVATE eval_pdr.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::odometry)
emloc_add_test(eval/eval_pdr_test SOURCES eval_pdr_test.cc LIBS emloc::eval_cli)

# ranking: radio-only graph node ranking per WiFi scan (eval_settings.cc: the --set overrides of
# ranking and sidechannel).
target_sources(emloc_eval_cli PRIVATE eval_ranking.cc eval_settings.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::sidechannel)
emloc_add_test(eval/eval_ranking_test SOURCES eval_ranking_test.cc LIBS emloc::eval_cli)

# colocation: co-location links across mapping paths + robust pose-graph verification.
target_sources(emloc_eval_cli PRIVATE eval_colocation.cc)
emloc_add_test(eval/eval_colocation_test SOURCES eval_colocation_test.cc LIBS emloc::eval_cli)

# sidechannel: PDR + EM-LOC particle filter replay of the test paths, vs A2 and A3.
target_sources(emloc_eval_cli PRIVATE eval_sidechannel.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::localizer emloc::replay emloc::sidechannel emloc::odometry)
emloc_add_test(eval/eval_sidechannel_test SOURCES eval_sidechannel_test.cc LIBS emloc::eval_cli)

# visual: the pose matcher on real images, k = 1 / exhaustive / negatives / COLMAP.
target_sources(emloc_eval_cli PRIVATE eval_visual.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::matcher emloc::mapping)
emloc_add_test(eval/eval_visual_test SOURCES eval_visual_test.cc LIBS emloc::eval_cli)
# End-to-end on 11 real templeRing views with the colmap binary (map build + COLMAP registration).
emloc_add_test(eval/eval_visual_colmap_test SOURCES eval_visual_colmap_test.cc
  LIBS emloc::eval_cli LABELS colmap TIMEOUT 600)
if(TARGET eval_eval_visual_colmap_test)
  add_dependencies(eval_eval_visual_colmap_test emloc_map)
endif()

# mapping: image-only map building against Middlebury ground truth.
target_sources(emloc_eval_cli PRIVATE eval_mapping.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::mapping)
emloc_add_test(eval/eval_mapping_test SOURCES eval_mapping_test.cc LIBS emloc::eval_cli emloc::core)

# simcal: the sensor simulator's model measured on a real ILC floor.
target_sources(emloc_eval_cli PRIVATE eval_simcal.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::simulation emloc::sidechannel)
emloc_add_test(eval/eval_simcal_test SOURCES eval_simcal_test.cc LIBS emloc::eval_cli)
# bowcal: the image side channel's FAB-MAP-style likelihood calibrated on real frames.
target_sources(emloc_eval_cli PRIVATE eval_bowcal.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::sidechannel emloc::matcher emloc::mapping)
emloc_add_test(eval/eval_bowcal_test SOURCES eval_bowcal_test.cc LIBS emloc::eval_cli)
# policy: the paper's experiment (efficiency table, timing, CDFs) on a scenario; scale: time and
# memory vs map size. Scenario (b): the synthetic building (SIMULATED,
# components/simulation/synthetic_building.h); scenario (a): real images with a COLMAP reference
# and SIMULATED side channels (real_images_scenario.cc).
target_sources(emloc_eval_cli PRIVATE eval_policy.cc eval_scale.cc policy_scenario.cc real_images_scenario.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::localizer emloc::matcher emloc::replay emloc::server
  emloc::simulation emloc::synthetic_building emloc::mapping)
emloc_add_test(eval/eval_policy_test SOURCES eval_policy_test.cc
  LIBS emloc::eval_cli emloc::localizer emloc::matcher emloc::replay emloc::synthetic_building)
if(TARGET eval_eval_policy_test)
  add_dependencies(eval_eval_policy_test emloc_eval)
endif()

# session: a map built from a recorded session against the session's ground truth (scale error,
# placement of the measured fingerprints, localisation through the shipped loop).
target_sources(emloc_eval_cli PRIVATE eval_session.cc)
target_link_libraries(emloc_eval_cli PRIVATE emloc::mapping emloc::localizer emloc::replay emloc::server emloc::simulation)
# reference: a map's cameras vs a reference reconstruction, robustly aligned.
target_sources(emloc_eval_cli PRIVATE eval_reference.cc)
emloc_add_test(eval/eval_reference_test SOURCES eval_reference_test.cc LIBS emloc::eval_cli emloc::simulation LABELS unit)
emloc_add_test(eval/eval_session_test SOURCES eval_session_test.cc LIBS emloc::eval_cli emloc::sensing emloc::simulation LABELS unit)
