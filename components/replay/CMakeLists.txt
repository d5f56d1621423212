# emloc::replay (no DDS) -- the one localisation loop offline: a device's timestamped streams
# through localizer::DeviceLocalizer and server::MatchService on a replay clock (replay.h). Every
# filter and policy figure of the evaluation comes from here.
emloc_add_library(replay INSTALL
  SOURCES replay.cc
  PUBLIC_LIBS emloc::localizer emloc::server emloc::core)

emloc_add_test(replay/replay_test SOURCES replay_test.cc
  LIBS emloc::replay emloc::simulation emloc::sensing LABELS unit TIMEOUT 300)
