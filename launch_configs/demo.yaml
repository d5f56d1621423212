# The bundled sample through every component, in one process (scripts/demo.sh step 4 prepares
# the map first: build/demo/corridor_sim.emloc, see below).
#
#   build/bin/emloc_launch launch_configs/demo.yaml
#
# Two devices, neither with a map file: each localizer reads its map from a map_server over DDS
# (map_source: server), and one pose matcher answers robot1's images:
#  - robot1, a robot with a camera on the corridor map (data/sample/corridor_floor1/corridor_map.emloc,
#    made by emloc_map build from the odd frames of the real 500-frame walk). Its REAL images are the
#    even frames 2..40 (the map never saw them), published at 2 Hz along the walk of the reference
#    reconstruction (data/sample/corridor_floor1/reference, aligned to the map on the odd frames it
#    shares). Its wheel odometry and WiFi are SIMULATED by sensor_sim (the corridor data set has no
#    radio), and so are the map's fingerprints (emloc_map simulate-sidechannels, same seed). The
#    scale is ASSUMED: 5 m per map unit (a 64 m corridor).
#  - phone1, a phone without camera: a REAL ILC walk (data/sample/ilc/site1_F3) with PDR on its real
#    IMU and the filter on the radio map of eight other real walks of that floor
#    (build/demo/site1_F3_map.emloc: `emloc_map radio --floor data/sample/ilc/site1_F3_map`, made by
#    scripts/demo.sh step 4), served by its own map_server.
# The monitors print live poses and a final table: localised share, error against ground truth
# (robot: the reference poses; phone: the walk's surveyed waypoints), pose-matcher stage times and
# the image -> 6-DoF fix latency, and serve a live view in a browser on this machine: robot1 over
# the corridor map's nodes and points at http://127.0.0.1:8088/, phone1 over the radio map's nodes
# at http://127.0.0.1:8089/, both as the map_servers serve them. A port in use fails the launch
# with a clear line.
launch:
  shutdown_timeout_s: 3

components:
  map_server:
    type: map_server
    parameters:
      map: ../build/demo/corridor_sim.emloc
  phone_map_server:                 # the radio map (map_id site1_F3_map, the file stem)
    type: map_server
    parameters:
      map: ../build/demo/site1_F3_map.emloc
  pose_matcher:
    type: pose_matcher
    parameters:
      map: ../build/demo/corridor_sim.emloc
      threads: 1
      max_features: 4096
      summary_period_s: 5

  robot1_sim:
    type: sensor_sim
    device_id: robot1
    parameters:
      colmap_model: ../data/sample/corridor_floor1/reference
      align_to_map: ../build/demo/corridor_sim.emloc
      metres_per_unit: 5.0          # ASSUMED scale of the monocular map
      kind: robot
      walk_speed_mps: 0.8           # 40 frames over ~8 m: 20 images at ~2 Hz
      seed: 7                       # the seed of emloc_map simulate-sidechannels
      image_dir: ../data/sample/corridor_floor1
      images_every: 2
      image_offset: 1               # frames 2, 4, ..., 40 (the map holds 1, 3, ..., 39)
      ground_truth_frame: world
      start_delay_ms: 1500
  robot1_localizer:
    type: localizer
    device_id: robot1
    parameters:
      map_source: server            # the map_server's map, read over DDS: no map file on the device
      map_id: corridor_sim
      metres_per_unit: 5.0
      camera: true
      use_magnetic: true
      propose_k: 5
      min_inliers: 8
      fix_valid_s: 3.0

  phone1_replay:
    type: sensor_replay
    device_id: phone1
    parameters:
      file: ../data/sample/ilc/site1_F3/5ddba028c5b77e0006b179f6.txt.gz
      speed: 2.0
      start_delay_ms: 1500
      shutdown_when_done: true      # the longer of the two walks ends the demo
  phone1_pdr:
    type: pdr
    device_id: phone1
    parameters:
      calibration_walks:
        - ../data/sample/ilc/site1_F3_map/5ddba02ac5b77e0006b179f8.txt.gz
        - ../data/sample/ilc/site1_F3_map/5dda74a19191710006b574de.txt.gz
        - ../data/sample/ilc/site1_F3_map/5dda749d9191710006b574dc.txt.gz
  phone1_localizer:
    type: localizer
    device_id: phone1
    parameters:
      map_source: server            # the radio map, read over DDS: no map file on the phone
      map_id: site1_F3_map
      camera: false

  robot_monitor:
    type: localization_monitor
    parameters:
      devices: [robot1]
      metres_per_unit: 5.0
      report_period_ms: 2000
      http_port: 8088               # live view: http://127.0.0.1:8088/ (this machine only)
      map_source: server            # draws the map the map_server serves
      map_id: corridor_sim
  phone_monitor:
    type: localization_monitor
    parameters:
      devices: [phone1]
      camera: false
      gt_max_gap_s: 30.0            # surveyed waypoints are seconds apart: interpolate between them
      report_period_ms: 2000
      http_port: 8089               # live view: http://127.0.0.1:8089/ (floor metres)
      map_source: server            # draws the radio map its map_server serves
      map_id: site1_F3_map
