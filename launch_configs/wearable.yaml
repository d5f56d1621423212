# A phone WITHOUT camera localising on real radio: a real ILC walk (bundled sample,
# data/sample/ilc, MIT licence) replayed as device phone1, PDR on its IMU and
# magnetometer, and the EM-LOC particle filter on the radio-only graph of the floor.
#
#   build/bin/emloc_launch launch_configs/wearable.yaml
#
# The bundled sample has only 3 walks of site1/F3, fewer than the floor protocol's
# split needs, so this config MAPS WITH 2 WALKS (the radio graph and the PDR
# calibration) and TESTS WITH THE THIRD (the replayed one, excluded from the map).
# CAVEAT: the three bundled walks lie in three separate parts of the floor (~90 m
# apart), so the 2-walk map does not cover the replayed walk: the pipeline runs end
# to end on a fresh clone, but its positions are not meaningful (median error 87 m,
# measured). For real accuracy use the full floor: set
#   floor: ../../shared/data/ilc/site1/F3     (the protocol's 72 other mapping paths)
# and keep exclude_walks (the replayed walk is a mapping path there): median error
# 1.7 m over DDS (ctest -R localizer/live_localizer_test).
# Outputs: emloc/phone1/pose (geometry_msgs/PoseWithCovarianceStamped, floor metres),
# emloc/node_belief, emloc/localization_status (coarse: no camera, no 6-DoF fix).
launch:
  shutdown_timeout_s: 2

components:
  phone1_replay:
    type: sensor_replay
    device_id: phone1
    parameters:
      file: ../data/sample/ilc/site1_F3/5ddba028c5b77e0006b179f6.txt.gz
      speed: 1.0
      shutdown_when_done: true
  phone1_pdr:
    type: pdr
    device_id: phone1
    parameters:
      # step length (alpha, b) and heading offset calibrated on the 2 mapping walks
      calibration_walks:
        - ../data/sample/ilc/site1_F3/5dda687c9191710006b5748d.txt.gz
        - ../data/sample/ilc/site1_F3/5dda68dcc5b77e0006b177e1.txt.gz
  phone1_localizer:
    type: localizer
    device_id: phone1
    parameters:
      floor: ../data/sample/ilc/site1_F3
      exclude_walks: [5ddba028c5b77e0006b179f6.txt.gz]
      num_particles: 2000
      camera: false
