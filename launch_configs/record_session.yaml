# Record a mapping session of robot1 over DDS: sensor_sim drives a SIMULATED robot along the
# bundled corridor walk (its COLMAP reference model; REAL frames 1, 3, .., 39; SIMULATED IMU,
# magnetometer, WiFi and wheel odometry, ground truth in floor metres; the scale is ASSUMED,
# 5 m per model unit), and sensor_recorder writes what robot1 publishes into a session folder:
#   build/sessions/robot1/trace.emtrace   the records (components/sensing/TRACE_FORMAT.md),
#                                         flushed every 2 s
#   build/sessions/robot1/images/         the frames as received
#   build/sessions/robot1/summary.json    counts, gaps and dropped samples, at the end
# Then `emloc_map build --session build/sessions/robot1 ...` makes a metric map from it
# (scripts/demo.sh step 5), and record_query.yaml records a second walk to localise on it.
# Run from the repository root (out_dir is relative to the working directory; a folder that
# already holds a session is refused):
#   build/bin/emloc_launch launch_configs/record_session.yaml
# On a real robot, replace robot1_sim by its camera, odometry and WiFi publishers.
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
      speed: 4.0
      image_dir: ../data/sample/corridor_floor1
      max_poses: 40
      images_every: 2               # frames 1, 3, ..., 39: the map's
      image_offset: 0
      start_delay_ms: 1000
      shutdown_when_done: true
  robot1_recorder:
    type: sensor_recorder
    device_id: robot1
    parameters:
      out_dir: build/sessions/robot1
      flush_period_ms: 2000
