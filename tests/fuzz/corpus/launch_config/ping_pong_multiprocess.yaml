# ping and pong in two processes (two DDS participants): emloc_launch starts
# `emloc_launch <this file> --process NAME` for each, forwards Ctrl-C and
# stops both when either ends.
#   build/bin/emloc_launch launch_configs/ping_pong_multiprocess.yaml
launch:
  shutdown_timeout_s: 2
components:
  pong:
    type: pong
    process: echo
    parameters:
      topic: demo/ping_mp
  ping:
    type: ping
    process: main
    parameters:
      topic: demo/ping_mp
      period_ms: 100
