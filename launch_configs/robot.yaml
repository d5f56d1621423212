# A robot with camera and wheel odometry (nav_msgs/Odometry on emloc/robot1/odom):
# odometry increments drive the filter (the robot case of issue 5), WiFi and images
# from the robot's sensors, match requests to a pose matcher (server.yaml).
#
# DEPENDS ON `sensor_sim` (branch `sim`, written in parallel) for the odometry, WiFi and
# image streams; this config names the blocks the localiser consumes and is tested once
# that component is merged. Simulated streams are marked so by sensor_sim.
#
#   build/bin/emloc_launch launch_configs/robot.yaml
launch:
  shutdown_timeout_s: 2

components:
  robot1_sim:                   # depends on branch `sim` (sensor_sim)
    type: sensor_sim
    device_id: robot1
    parameters:
      map: corridor.emap
      metres_per_unit: 1.0
      images: ../shared/data/corridor/floor1
      odometry: true
      wifi: true
      image_rate_hz: 2.0
  robot1_localizer:
    type: localizer
    device_id: robot1
    parameters:
      map: corridor.emap
      metres_per_unit: 1.0
      camera: true
      use_magnetic: false
      odom_sigma_per_m: 0.05      # used when the Odometry messages carry no covariance
      odom_yaw_sigma_per_m: 0.02
      propose_k: 10
      min_inliers: 8
      match_timeout_s: 2.0
      fix_valid_s: 5.0
