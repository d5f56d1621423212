# A second walk of robot1 along the bundled corridor, recorded like record_session.yaml, to
# localise on the map built from that session (scripts/demo.sh step 5): the same SIMULATED world
# (seed 7: the same access points and fields) with other sensor noise (noise_seed 8), and the
# REAL frames 2, 4, ..., 40, which the map does not hold. Written to build/sessions/robot1_query.
#   build/bin/emloc_launch launch_configs/record_query.yaml
launch:
  shutdown_timeout_s: 5

components:
  robot1_sim:
    type: sensor_sim
    device_id: robot1
    parameters:
      colmap_model: ../data/sample/corridor_floor1/reference
      metres_per_unit: 5.0
      kind: robot
      walk_speed_mps: 0.8
      seed: 7
      noise_seed: 8
      speed: 4.0
      image_dir: ../data/sample/corridor_floor1
      max_poses: 40
      images_every: 2               # frames 2, 4, ..., 40: not in the map
      image_offset: 1
      start_delay_ms: 1000
      shutdown_when_done: true
  robot1_recorder:
    type: sensor_recorder
    device_id: robot1
    parameters:
      out_dir: build/sessions/robot1_query
      flush_period_ms: 2000
