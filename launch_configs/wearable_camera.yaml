# A wearable WITH camera (e.g. smart glasses) on the corridor map: the person walks the corridor
# reference path, PDR runs on the (SIMULATED) IMU, WiFi and magnetometer are SIMULATED, the images
# are the REAL bundled even frames (the map never saw them). Needs the simulated-fingerprint map
# and a map_server + pose matcher serving it (server.yaml), see robot.yaml for the commands.
#   build/bin/emloc_launch launch_configs/wearable_camera.yaml
launch:
  shutdown_timeout_s: 2

components:
  glasses1_sim:
    type: sensor_sim
    device_id: glasses1
    parameters:
      colmap_model: ../data/sample/corridor_floor1/reference
      align_to_map: ../build/demo/corridor_sim.emloc
      metres_per_unit: 5.0
      kind: person
      walk_speed_mps: 0.8
      seed: 7
      image_dir: ../data/sample/corridor_floor1
      images_every: 2
      image_offset: 1
      ground_truth_frame: world
      shutdown_when_done: true
  glasses1_pdr:
    type: pdr
    device_id: glasses1
  glasses1_localizer:
    type: localizer
    device_id: glasses1
    parameters:
      map_source: server          # the map the map_server serves: no map file on the glasses
      map_id: corridor_sim
      metres_per_unit: 5.0
      camera: true
      propose_k: 5
      min_inliers: 8
      fix_valid_s: 3.0
  monitor:
    type: localization_monitor
    parameters:
      devices: [glasses1]
      metres_per_unit: 5.0
      report_period_ms: 2000
