#include "emloc/runtime/dds.h"

#include <cstdlib>
#include <thread>

namespace emloc::runtime {
namespace {

constexpr char kWho[] = "dds";

std::string DescribeTopic(const std::string& topic) {
  return topic.empty() ? "" : " (topic '" + topic + "')";
}

}  // namespace

std::string RetcodeString(dds_return_t code) {
  return std::string(dds_strretcode(code)) + " (" + std::to_string(code) + ")";
}

DdsError::DdsError(const std::string& call, const std::string& topic, dds_return_t code)
    : std::runtime_error(call + DescribeTopic(topic) + ": " + RetcodeString(code)), code_(code) {}

DdsError::DdsError(const std::string& message) : std::runtime_error(message) {}

std::string RosTopicName(const std::string& name) {
  const size_t first = name.find_first_not_of('/');
  if (first == std::string::npos) {
    throw std::invalid_argument("RosTopicName: empty topic name '" + name + "'");
  }
  return "rt/" + name.substr(first);
}

dds_domainid_t DomainFromEnvironment() {
  const char* env = std::getenv("EMLOC_DDS_DOMAIN");
  if (env == nullptr || *env == '\0') return DDS_DOMAIN_DEFAULT;
  char* end = nullptr;
  const long id = std::strtol(env, &end, 10);
  // 232: the largest id whose RTPS port numbers (7400 + 250 * id + ...) fit.
  if (end == env || *end != '\0' || id < 0 || id > 232) {
    throw std::invalid_argument(std::string("EMLOC_DDS_DOMAIN='") + env +
                                "' is not a domain id in [0, 232]");
  }
  return static_cast<dds_domainid_t>(id);
}

Participant::Participant(dds_domainid_t domain, const std::string& config_xml) {
  if (!config_xml.empty()) {
    if (domain == DDS_DOMAIN_DEFAULT) {
      throw DdsError("dds_create_domain: a configuration needs an explicit domain id, "
                     "not DDS_DOMAIN_DEFAULT");
    }
    domain_ = dds_create_domain(domain, config_xml.c_str());
    if (domain_ < 0) {
      throw DdsError("dds_create_domain(" + std::to_string(domain) + ")", "", domain_);
    }
  }
  participant_ = dds_create_participant(domain, nullptr, nullptr);
  if (participant_ < 0) {
    const dds_return_t rc = participant_;
    if (domain_ > 0) dds_delete(domain_);
    throw DdsError("dds_create_participant(domain " +
                       (domain == DDS_DOMAIN_DEFAULT ? std::string("default")
                                                     : std::to_string(domain)) +
                       ")",
                   "", rc);
  }
  const dds_return_t rc = dds_get_domainid(participant_, &domain_id_);
  if (rc != DDS_RETCODE_OK) {
    Log(LogLevel::kWarn, kWho, "dds_get_domainid: " + RetcodeString(rc));
  }
}

Participant::~Participant() {
  // Deleting the participant deletes its topics and any remaining children.
  dds_return_t rc = dds_delete(participant_);
  if (rc != DDS_RETCODE_OK) {
    Log(LogLevel::kWarn, kWho, "dds_delete(participant): " + RetcodeString(rc));
  }
  if (domain_ > 0) {
    rc = dds_delete(domain_);
    if (rc != DDS_RETCODE_OK) Log(LogLevel::kWarn, kWho, "dds_delete(domain): " + RetcodeString(rc));
  }
}

dds_entity_t Participant::FindOrCreateTopic(const dds_topic_descriptor_t* descriptor,
                                            const std::string& name) {
  std::lock_guard<std::mutex> lock(topics_mutex_);
  const auto it = topics_.find(name);
  if (it != topics_.end()) {
    if (it->second.descriptor != descriptor) {
      throw DdsError("topic '" + name + "' already has type " + it->second.descriptor->m_typename +
                     " in this participant, cannot use it with type " + descriptor->m_typename);
    }
    return it->second.topic;
  }
  const dds_entity_t topic = dds_create_topic(participant_, descriptor, name.c_str(), nullptr, nullptr);
  if (topic < 0) throw DdsError("dds_create_topic", name, topic);
  topics_.emplace(name, TopicEntry{topic, descriptor});
  return topic;
}

namespace detail {

dds_entity_t CreateWriterEntity(Participant& participant, const dds_topic_descriptor_t* descriptor,
                                const std::string& topic_name, const QosProfile& qos) {
  std::string error;
  if (!qos.Check(&error)) {
    throw DdsError("dds_create_writer (topic '" + topic_name + "'): QoS " + qos.name + ": " + error);
  }
  const dds_entity_t topic = participant.FindOrCreateTopic(descriptor, topic_name);
  const QosPtr dds_qos = qos.CreateOwned();
  const dds_entity_t writer = dds_create_writer(participant.handle(), topic, dds_qos.get(), nullptr);
  if (writer < 0) throw DdsError("dds_create_writer", topic_name, writer);
  return writer;
}

dds_entity_t CreateReaderEntity(Participant& participant, const dds_topic_descriptor_t* descriptor,
                                const std::string& topic_name, const QosProfile& qos,
                                const dds_listener_t* listener) {
  std::string error;
  if (!qos.Check(&error)) {
    throw DdsError("dds_create_reader (topic '" + topic_name + "'): QoS " + qos.name + ": " + error);
  }
  const dds_entity_t topic = participant.FindOrCreateTopic(descriptor, topic_name);
  const QosPtr dds_qos = qos.CreateOwned();
  const dds_entity_t reader = dds_create_reader(participant.handle(), topic, dds_qos.get(), listener);
  if (reader < 0) throw DdsError("dds_create_reader", topic_name, reader);
  return reader;
}

void DeleteEntity(dds_entity_t entity, const char* what, const std::string& topic_name) {
  const dds_return_t rc = dds_delete(entity);
  if (rc == DDS_RETCODE_OK) return;
  // Already gone with its participant: a destruction-order slip, not a fault.
  const LogLevel level = rc == DDS_RETCODE_BAD_PARAMETER || rc == DDS_RETCODE_ALREADY_DELETED
                             ? LogLevel::kDebug
                             : LogLevel::kWarn;
  Log(level, kWho,
      std::string("dds_delete(") + what + ")" + DescribeTopic(topic_name) + ": " + RetcodeString(rc));
}

uint32_t PublicationMatched(dds_entity_t writer, const std::string& topic_name) {
  dds_publication_matched_status_t status{};
  const dds_return_t rc = dds_get_publication_matched_status(writer, &status);
  if (rc != DDS_RETCODE_OK) {
    Log(LogLevel::kWarn, kWho,
        "dds_get_publication_matched_status" + DescribeTopic(topic_name) + ": " + RetcodeString(rc));
    return 0;
  }
  return status.current_count;
}

uint32_t SubscriptionMatched(dds_entity_t reader, const std::string& topic_name) {
  dds_subscription_matched_status_t status{};
  const dds_return_t rc = dds_get_subscription_matched_status(reader, &status);
  if (rc != DDS_RETCODE_OK) {
    Log(LogLevel::kWarn, kWho,
        "dds_get_subscription_matched_status" + DescribeTopic(topic_name) + ": " +
            RetcodeString(rc));
    return 0;
  }
  return status.current_count;
}

bool WaitForCount(const std::function<uint32_t()>& count, size_t n,
                  std::chrono::milliseconds timeout) {
  // Polling keeps the entity's status mask (and so its listener) untouched; a
  // match takes milliseconds, so 5 ms granularity costs nothing.
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    if (count() >= n) return true;
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

void ReaderCore::CountInvalid(const std::string& why) {
  ++invalid;
  // One key per field, so a second kind of fault is not hidden by the first.
  log.Log(LogLevel::kWarn, "invalid:" + why.substr(0, why.find(':')), kWho,
          "dropped invalid sample on topic '" + topic_name + "': " + why);
}

void ReaderCore::CountCallbackError(const std::string& what) {
  ++callback_errors;
  log.Log(LogLevel::kError, "callback", kWho,
          "callback on topic '" + topic_name + "' threw: " + what);
}

void ReaderCore::CountTakeError(const char* call, dds_return_t code) {
  if (closing) {
    Log(LogLevel::kDebug, kWho,
        std::string(call) + " on topic '" + topic_name + "' while closing: " + RetcodeString(code));
    return;
  }
  ++take_errors;
  log.Log(LogLevel::kError, call, kWho,
          std::string(call) + " on topic '" + topic_name + "': " + RetcodeString(code));
}

ReaderStats ReaderCore::Snapshot() const {
  ReaderStats stats;
  // received is read last: a concurrent sample then never makes delivered()
  // negative (invalid <= received at every instant is not guaranteed otherwise).
  stats.invalid = invalid.load();
  stats.callback_errors = callback_errors.load();
  stats.take_errors = take_errors.load();
  stats.received = received.load();
  return stats;
}

}  // namespace detail
}  // namespace emloc::runtime
