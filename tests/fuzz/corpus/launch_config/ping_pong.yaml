# Two test components in one process, sharing one DDS participant:
# ping publishes std_msgs/Header on rt/demo/ping, pong echoes it on
# rt/demo/ping_echo, ping reports the round-trip times.
#   build/bin/emloc_launch launch_configs/ping_pong.yaml          # Ctrl-C to stop
#   build/bin/emloc_launch launch_configs/ping_pong.yaml --duration 3
launch:
  shutdown_timeout_s: 2
components:
  pong:
    type: pong
    parameters:
      topic: demo/ping
  ping:
    type: ping
    parameters:
      topic: demo/ping
      period_ms: 100
      # count: 20        # end the launch after 20 echoes
