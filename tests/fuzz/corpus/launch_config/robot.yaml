# A robot with a camera and wheel odometry on the corridor map, against the shared server
# (server.yaml, same DDS domain and topic prefix): its map_server serves the map the robot reads
# over DDS (map_source: server, no map file here) and its pose matcher answers the images.
# Inputs here come from sensor_sim along the corridor reference walk: REAL images (the bundled
# even frames, which the map never saw) with SIMULATED wheel odometry (nav_msgs/Odometry on
# emloc/robot1/odom) and WiFi; the map's fingerprints must be simulated with the same seed, and
# the scale is ASSUMED (5 m per map unit):
#   build/bin/emloc_map simulate-sidechannels --map data/sample/corridor_floor1/corridor_map.emloc \
#       --out build/demo/corridor_sim.emloc --metres-per-unit 5 --seed 7
#   build/bin/emloc_launch launch_configs/server.yaml &   # with map: ../build/demo/corridor_sim.emloc
#   build/bin/emloc_launch launch_configs/robot.yaml
# On a real robot, replace robot1_sim by the robot's camera (the `camera` component) and its
# odometry publisher (nav_msgs/Odometry on emloc/robot1/odom) and WiFi scanner.
launch:
  shutdown_timeout_s: 2

components:
  robot1_sim:
    type: sensor_sim
    device_id: robot1
    parameters:
      colmap_model: ../data/sample/corridor_floor1/reference
      align_to_map: ../build/demo/corridor_sim.emloc
      metres_per_unit: 5.0
      kind: robot
      walk_speed_mps: 0.8
      seed: 7
      image_dir: ../data/sample/corridor_floor1
      images_every: 2
      image_offset: 1
      ground_truth_frame: world
      shutdown_when_done: true
  robot1_localizer:
    type: localizer
    device_id: robot1
    parameters:
      map_source: server          # the map the map_server serves: no map file on the robot
      map_id: corridor_sim
      metres_per_unit: 5.0
      camera: true
      match_input: image          # features: extract SIFT on the robot, send keypoints + descriptors
      odom_sigma_per_m: 0.05      # used when the Odometry messages carry no covariance
      odom_yaw_sigma_per_m: 0.02
      propose_k: 5
      min_inliers: 8
      match_timeout_s: 2.0
      fix_valid_s: 3.0
  monitor:
    type: localization_monitor
    parameters:
      devices: [robot1]
      metres_per_unit: 5.0
      report_period_ms: 2000
