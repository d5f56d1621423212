# A phone WITHOUT camera localising on real radio: a real ILC walk (bundled sample,
# data/sample/ilc, MIT licence) replayed as device phone1, PDR on its IMU and
# magnetometer, and the EM-LOC particle filter on the radio-only map made from
# eight other real walks of the same floor that pass the replayed walk
# (data/sample/ilc/site1_F3_map; see data/sample/README.md), which a map_server serves:
# the phone has no map file, it reads the map over DDS. A localization_monitor
# scores the poses against the replay's ground-truth waypoints.
#
#   build/bin/emloc_map radio --floor data/sample/ilc/site1_F3_map --out build/demo/site1_F3_map.emloc
#   build/bin/emloc_launch launch_configs/wearable.yaml
#
# (scripts/demo.sh step 4 writes that map too.) For the whole floor (the protocol's 72 other
# mapping paths of ../shared/data), make the map with
#   --floor ../shared/data/ilc/site1/F3 --exclude 5ddba028c5b77e0006b179f6.txt.gz
# (the replayed walk is a mapping path there). Without a map_server, the localizer builds the same
# map itself from the walks: `floor: ../data/sample/ilc/site1_F3_map` instead of map_source.
# Outputs: emloc/phone1/pose (geometry_msgs/PoseWithCovarianceStamped, floor metres),
# emloc/node_belief, emloc/localization_status (coarse: no camera, no 6-DoF fix).
launch:
  shutdown_timeout_s: 2

components:
  map_server:
    type: map_server
    parameters:
      map: ../build/demo/site1_F3_map.emloc
  phone1_replay:
    type: sensor_replay
    device_id: phone1
    parameters:
      file: ../data/sample/ilc/site1_F3/5ddba028c5b77e0006b179f6.txt.gz
      speed: 2.0
      start_delay_ms: 1500  # the localizer reads its map from the map_server first
      shutdown_when_done: true
  phone1_pdr:
    type: pdr
    device_id: phone1
    parameters:
      # step length (alpha, b) and heading offset calibrated on the map's walks
      calibration_walks:
        - ../data/sample/ilc/site1_F3_map/5ddba02ac5b77e0006b179f8.txt.gz
        - ../data/sample/ilc/site1_F3_map/5dda74a19191710006b574de.txt.gz
        - ../data/sample/ilc/site1_F3_map/5dda749d9191710006b574dc.txt.gz
  phone1_localizer:
    type: localizer
    device_id: phone1
    parameters:
      map_source: server    # map_id: the first map announced (this config's one map_server)
      num_particles: 2000
      camera: false
  monitor:
    type: localization_monitor
    parameters:
      devices: [phone1]
      camera: false
      gt_max_gap_s: 30.0      # surveyed waypoints are seconds apart: interpolate between them
      report_period_ms: 2000
