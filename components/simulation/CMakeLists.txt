# emloc::simulation (no DDS) -- the SIMULATED side channels for image data without radio: sensor
# and field models calibrated on the real ILC data (emloc_eval simcal), trajectories from camera
# maps and COLMAP models, simulated traces and map fingerprints. The sensor_sim DDS component is
# in component.cmake (included after the runtime).
emloc_add_library(simulation INSTALL
  SOURCES sensor_model.cc trajectory.cc simulate.cc calibration.cc
  PUBLIC_LIBS emloc::core Eigen3::Eigen
  PRIVATE_LIBS emloc::odometry emloc::sidechannel emloc::mapping)

emloc_add_test(simulation/sensor_model_test SOURCES sensor_model_test.cc LIBS emloc::simulation LABELS unit)
emloc_add_test(simulation/trajectory_test SOURCES trajectory_test.cc
  LIBS emloc::simulation emloc::mapping LABELS unit)
emloc_add_test(simulation/simulate_test SOURCES simulate_test.cc
  LIBS emloc::simulation emloc::odometry emloc::sidechannel)
# The calibration on the real ILC floor is tested through `emloc_eval simcal`
# (tools/eval/eval_simcal_test.cc).

# emloc::synthetic_building (no DDS): the SIMULATED multi-floor building of the policy experiment
# (emloc_eval policy --synthetic, emloc_eval scale): corridors, rooms, look-alike sections, WiFi
# and magnetic fields, query walks with projected keypoints. Its own library, since it builds the
# localizer's and matcher's inputs and the simulation library is below both.
emloc_add_library(synthetic_building INSTALL
  SOURCES synthetic_building.cc
  PUBLIC_LIBS emloc::core emloc::localizer emloc::matcher emloc::odometry
  PRIVATE_LIBS emloc::sidechannel)
