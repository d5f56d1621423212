#include "emloc/runtime/qos.h"

#include <new>

namespace emloc::runtime {

QosProfile QosProfile::Sensor(int32_t depth) {
  QosProfile profile;
  profile.name = "sensor";
  profile.reliable = false;
  profile.transient_local = false;
  profile.depth = depth;
  return profile;
}

QosProfile QosProfile::State(int32_t depth) {
  QosProfile profile;
  profile.name = "state";
  profile.reliable = true;
  profile.transient_local = false;
  profile.depth = depth;
  return profile;
}

QosProfile QosProfile::Map(int32_t depth) {
  QosProfile profile;
  profile.name = "map";
  profile.reliable = true;
  profile.transient_local = true;
  profile.depth = depth;
  // Late joiners get exactly what a live reader of the same depth would hold:
  // the last `depth` samples of every instance, for any number of instances.
  profile.durability_service_depth = depth;
  profile.durability_service_max_samples = -1;
  profile.durability_service_max_instances = -1;
  profile.durability_service_max_samples_per_instance = -1;
  return profile;
}

QosProfile QosProfile::Presence(std::chrono::milliseconds lease) {
  QosProfile profile = Map(1);
  profile.name = "presence";
  profile.liveliness_lease = lease;
  return profile;
}

std::optional<QosProfile> QosProfile::FromName(const std::string& name, int32_t depth,
                                               std::string* error) {
  std::optional<QosProfile> profile;
  if (name == "sensor") {
    profile = depth > 0 ? Sensor(depth) : Sensor();
  } else if (name == "state") {
    profile = depth > 0 ? State(depth) : State();
  } else if (name == "map") {
    profile = depth > 0 ? Map(depth) : Map();
  } else if (error != nullptr) {
    *error = "unknown QoS profile '" + name + "' (expected sensor, state or map)";
  }
  return profile;
}

bool QosProfile::Check(std::string* error) const {
  auto fail = [error](const std::string& why) {
    if (error != nullptr) *error = why;
    return false;
  };
  if (!keep_all && depth <= 0) return fail("depth " + std::to_string(depth) + " must be > 0");
  if (max_blocking_time.count() < 0) return fail("max_blocking_time must be >= 0");
  if (liveliness_lease.count() < 0) return fail("liveliness_lease must be >= 0 (0: infinite)");
  if (transient_local) {
    if (durability_service_depth <= 0) {
      return fail("durability_service_depth " + std::to_string(durability_service_depth) +
                  " must be > 0");
    }
    // DDS requires history depth <= max_samples_per_instance when bounded.
    if (durability_service_max_samples_per_instance >= 0 &&
        durability_service_max_samples_per_instance < durability_service_depth) {
      return fail("durability_service_max_samples_per_instance < durability_service_depth");
    }
  }
  return true;
}

dds_qos_t* QosProfile::Create() const {
  dds_qos_t* qos = dds_create_qos();
  if (qos == nullptr) throw std::bad_alloc();
  dds_qset_reliability(qos, reliable ? DDS_RELIABILITY_RELIABLE : DDS_RELIABILITY_BEST_EFFORT,
                       DDS_MSECS(max_blocking_time.count()));
  dds_qset_durability(qos, transient_local ? DDS_DURABILITY_TRANSIENT_LOCAL
                                           : DDS_DURABILITY_VOLATILE);
  dds_qset_history(qos, keep_all ? DDS_HISTORY_KEEP_ALL : DDS_HISTORY_KEEP_LAST,
                   keep_all ? 1 : depth);
  if (transient_local) {
    dds_qset_durability_service(qos, 0, DDS_HISTORY_KEEP_LAST, durability_service_depth,
                                durability_service_max_samples,
                                durability_service_max_instances,
                                durability_service_max_samples_per_instance);
  }
  if (liveliness_lease.count() > 0) {
    dds_qset_liveliness(qos, DDS_LIVELINESS_AUTOMATIC, DDS_MSECS(liveliness_lease.count()));
  }
  return qos;
}

std::string QosProfile::ToString() const {
  std::string text = name + "(" + (reliable ? "reliable" : "best-effort") + ", " +
                     (transient_local ? "transient-local" : "volatile") + ", ";
  text += keep_all ? "keep-all" : "keep-last " + std::to_string(depth);
  if (transient_local) {
    text += ", durability-service keep-last " + std::to_string(durability_service_depth);
  }
  if (liveliness_lease.count() > 0) {
    text += ", liveliness lease " + std::to_string(liveliness_lease.count()) + " ms";
  }
  return text + ")";
}

}  // namespace emloc::runtime
