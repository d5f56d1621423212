# A wearable WITH camera: simulated IMU / magnetometer / WiFi along a COLMAP camera
# path plus the real frames of that path, PDR, the localiser with a camera map, and
# match requests to a pose matcher (launch_configs/server.yaml, or one on-device).
#
# DEPENDS ON `sensor_sim` (branch `sim`, written in parallel): this config names the
# blocks the localiser consumes and is tested once that component is merged. Every
# radio / inertial sample of sensor_sim is SIMULATED (calibrated on ../shared/data/ilc).
#
#   build/bin/emloc_launch launch_configs/wearable_camera.yaml
# The map: `emloc_map build --images ../shared/data/corridor/floor1 --out corridor.emap`
# (README), with fingerprints attached to its nodes.
launch:
  shutdown_timeout_s: 2

components:
  cam1_sim:                     # depends on branch `sim` (sensor_sim)
    type: sensor_sim
    device_id: cam1
    parameters:
      map: corridor.emap        # camera path = the map's node poses
      metres_per_unit: 1.0
      images: ../shared/data/corridor/floor1
      imu: true
      magnetic: true
      wifi: true
      image_rate_hz: 2.0
  cam1_pdr:
    type: pdr
    device_id: cam1
    parameters:
      alpha_m_per_hz: 0.3
      b_m: 0.2
  cam1_localizer:
    type: localizer
    device_id: cam1
    parameters:
      map: corridor.emap
      metres_per_unit: 1.0
      camera: true
      propose_k: 10
      min_inliers: 8
      match_timeout_s: 2.0
      fix_valid_s: 5.0
