# The shared server: one map server and one pose matcher serving every device in the DDS domain.
# Two processes, so each can also run alone and be restarted on its own:
#   build/bin/emloc_launch launch_configs/server.yaml                     # both
#   build/bin/emloc_launch launch_configs/server.yaml --process matcher   # only the pose matcher
# The map (relative paths are resolved beside this file), e.g. the bundled templeRing views:
#   build/bin/emloc_map build --images data/sample/templeRing --workspace build/ws_temple \
#       --out build/maps/temple.emloc
# Topics (components/runtime/topic_names.h): emloc/map_info, emloc/map_shard_request, emloc/map_node,
# emloc/match_request, emloc/match_result, emloc/matcher_presence. Devices name the map as map_id
# "temple" (the file stem). More matchers: run `--process matcher` of this file on other machines
# (each with its copy of the map); they split the devices between them and take over a dead one's
# (components/server/README.md, "Several matchers").
launch:
  shutdown_timeout_s: 3
components:
  map_server:
    type: map_server
    process: map
    parameters:
      map: ../build/maps/temple.emloc
  pose_matcher:
    type: pose_matcher
    process: matcher
    parameters:
      map: ../build/maps/temple.emloc
      threads: 2                # two worker threads, each with its own index cache
      max_features: 4096
      min_inliers: 8            # for requests that carry min_inliers 0
      max_queue_per_device: 1   # the newest request of a device wins; older ones are answered "superseded"
      cache_mb: 256
      summary_period_s: 10
