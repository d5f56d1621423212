#pragma once

// QoS profiles of the project's topics (DESIGN.md, "Topics"):
//   sensor  best-effort, keep-last, volatile    high-rate streams, newest wins
//   state   reliable, keep-last, volatile       poses, beliefs, requests, results
//   map     reliable, keep-last, transient-local with an explicit durability
//           service history, so a late-joining reader still gets the last
//           sample of every instance (MapInfo per map_id, MapNode per node)
//   presence  map's policies plus automatic liveliness with a finite lease:
//           an instance loses its writer (NOT_ALIVE_NO_WRITERS) within the
//           lease when the writing process stops or dies (MatcherPresence)
// Matching needs compatible QoS on both sides: a reliable reader does not
// match a best-effort writer, a transient-local reader does not match a
// volatile writer. Use the same profile for a topic everywhere.
//
// Threading: a QosProfile is a plain value. Create() returns a fresh dds_qos_t
// owned by the caller.

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include <dds/dds.h>

namespace emloc::runtime {

struct QosDeleter {
  void operator()(dds_qos_t* qos) const { dds_delete_qos(qos); }
};
using QosPtr = std::unique_ptr<dds_qos_t, QosDeleter>;

struct QosProfile {
  // "sensor", "state", "map" for the factories below; free text otherwise.
  std::string name = "state";
  // Reliable (retransmit until acknowledged) or best-effort.
  bool reliable = true;
  // Transient-local: the writer keeps its history for late-joining readers.
  bool transient_local = false;
  // History: keep-all, or keep-last `depth` samples per instance.
  bool keep_all = false;
  int32_t depth = 10;
  // How long a reliable write may block when the history is full (keep-all).
  std::chrono::milliseconds max_blocking_time{100};
  // Durability service (transient-local only): what the writer keeps for late
  // joiners. Cyclone sizes the writer's transient-local history from it.
  int32_t durability_service_depth = 1;
  // Resource limits of the durability service; -1 is unlimited.
  int32_t durability_service_max_samples = -1;
  int32_t durability_service_max_instances = -1;
  int32_t durability_service_max_samples_per_instance = -1;
  // Automatic liveliness lease; 0 is infinite (DDS's default). A reader matches
  // a writer only when the writer's lease is <= the reader's.
  std::chrono::milliseconds liveliness_lease{0};

  static QosProfile Sensor(int32_t depth = 5);
  static QosProfile State(int32_t depth = 10);
  static QosProfile Map(int32_t depth = 1);
  static QosProfile Presence(std::chrono::milliseconds lease);

  // The profile called `name` ("sensor" | "state" | "map"); depth <= 0 keeps the
  // profile's default depth. std::nullopt and *error set when the name is
  // unknown (launch configs report it with file, component and key).
  static std::optional<QosProfile> FromName(const std::string& name, int32_t depth = 0,
                                            std::string* error = nullptr);

  // False (and *error says which field) when the settings are inconsistent.
  bool Check(std::string* error) const;

  // A new dds_qos_t the caller must dds_delete_qos(); CreateOwned() wraps it.
  dds_qos_t* Create() const;
  QosPtr CreateOwned() const { return QosPtr(Create()); }

  // "map(reliable, transient-local, keep-last 1)" for logs.
  std::string ToString() const;
};

}  // namespace emloc::runtime
