# Live sensing: three real phone walks from the Indoor Location Competition
# (data/sample/ilc, MIT licence) replayed as three devices over Cyclone DDS, at
# 4x real time, and watched by a monitor that validates every sample. All four
# components run in one process and share one DDS participant.
#
#   build/bin/emloc_launch launch_configs/sensing.yaml   (scripts/demo.sh step 1)
launch:
  shutdown_timeout_s: 2

components:
  phone1:
    type: sensor_replay
    device_id: phone1
    parameters:
      file: ../data/sample/ilc/site1_F3/5dda68dcc5b77e0006b177e1.txt.gz
      speed: 4.0
  phone2:
    type: sensor_replay
    device_id: phone2
    parameters:
      file: ../data/sample/ilc/site1_F3/5dda687c9191710006b5748d.txt.gz
      speed: 4.0
  phone3:
    type: sensor_replay
    device_id: phone3
    parameters:
      file: ../data/sample/ilc/site1_F3/5ddba028c5b77e0006b179f6.txt.gz
      speed: 4.0
  monitor:
    type: sensor_monitor
    parameters:
      devices: [phone1, phone2, phone3]
      report_period_ms: 2000
      shutdown_when_idle_s: 1.5
