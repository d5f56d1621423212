# emloc::simulation (no DDS) -- the SIMULATED side channels for image data without radio: sensor
# and field models calibrated on the real ILC data (emloc_eval simcal), trajectories from camera
# maps and COLMAP models, simulated traces and map fingerprints. The sensor_sim DDS component is
# in component.cmake (included after the runtime).
emloc_add_library(simulation
  SOURCES sensor_model.cc trajectory.cc simulate.cc calibration.cc
  PUBLIC_LIBS emloc::sensing emloc::core Eigen3::Eigen
  PRIVATE_LIBS emloc::odometry emloc::sidechannel emloc::mapping)

emloc_add_test(simulation/sensor_model_test SOURCES sensor_model_test.cc LIBS emloc::simulation LABELS unit)
emloc_add_test(simulation/trajectory_test SOURCES trajectory_test.cc
  LIBS emloc::simulation emloc::mapping LABELS unit)
emloc_add_test(simulation/simulate_test SOURCES simulate_test.cc
  LIBS emloc::simulation emloc::odometry emloc::sidechannel)
# The calibration on the real ILC floor is tested through `emloc_eval simcal`
# (components/eval/eval_simcal_test.cc).
# emloc_map simulate-sidechannels (mapping/map_cli.cc).
emloc_add_test(simulation/simulate_cli_test SOURCES simulate_cli_test.cc LIBS emloc::map_cli emloc::core LABELS unit)
