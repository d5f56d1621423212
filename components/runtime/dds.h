#pragma once

// Typed RAII wrappers over the Cyclone DDS C API (0.10): Participant,
// Writer<T>, Reader<T>, for the idlc-generated C types of idl/msg
// (TopicTraits<T> in topic_types.h lists them).
//
// Errors: constructors throw DdsError naming the dds_* call, the topic and
// dds_strretcode(); everything else returns bool/counters and logs. Readers
// validate every sample (validate.h) and drop invalid ones before the callback.
//
// Ownership and lifetime: a Writer/Reader creates its entity inside the
// Participant's DDS participant and deletes it in its destructor. Destroy all
// Writers and Readers before their Participant (Cyclone deletes children with
// the participant, so a late destructor only logs at debug level). Topic
// entities are owned by the Participant, one per topic name, shared by all its
// Writers and Readers and deleted with it.
//
// Threading: Write(), MatchedReaders(), stats() are safe from any thread.
// Reader callbacks (Dispatch::kListener, the default) run on a Cyclone
// thread: the receive thread for samples from other processes, but for a
// writer in the same process Cyclone 0.10 delivers synchronously, so the
// callback runs on the thread calling Writer::Write(), inside that call.
// Consequences, all observed with Cyclone 0.10.2:
//  - guard component state with a mutex, and never hold a lock across
//    Write() that a callback in the same process may take;
//  - a synchronous cycle deadlocks: callback of reader A writes topic X,
//    whose in-process reader's callback writes a topic read by A again. Cyclone
//    waits for A's running callback before calling it again, on the same
//    thread. Break such cycles with Dispatch::kOwnThread, which also keeps
//    heavy callbacks (matching, RANSAC) off the publisher's thread;
//  - never destroy a Reader from inside its own callback (dds_delete waits
//    for the callback; kOwnThread joins its thread).

#include <dds/dds.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <system_error>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "emloc/runtime/log.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/topic_types.h"

namespace emloc::runtime {

// "Bad Parameter (-3)": dds_strretcode plus the number.
std::string RetcodeString(dds_return_t code);

class DdsError : public std::runtime_error {
 public:
  // what(): "<call> (topic '<topic>'): <RetcodeString(code)>"; topic may be empty.
  DdsError(const std::string& call, const std::string& topic, dds_return_t code);
  // A failure without a DDS return code (e.g. a topic type clash).
  explicit DdsError(const std::string& message);
  dds_return_t code() const { return code_; }

 private:
  dds_return_t code_ = DDS_RETCODE_ERROR;
};

// ROS 2's topic name mapping: "/emloc/phone1/pose" -> "rt/emloc/phone1/pose".
// Leading '/' are stripped. Throws std::invalid_argument for an empty name.
std::string RosTopicName(const std::string& name);

// One DDS domain participant.
class Participant {
 public:
  // config_xml empty: join `domain` with the process-wide configuration
  // (CYCLONEDDS_URI). Otherwise create the domain explicitly from this
  // Cyclone XML (a <CycloneDDS> fragment or file:// URI, e.g. with DDS
  // Security settings) with dds_create_domain; `domain` must then be explicit
  // (not DDS_DOMAIN_DEFAULT) and not yet exist in this process. The domain is
  // deleted with the Participant.
  explicit Participant(dds_domainid_t domain = DDS_DOMAIN_DEFAULT,
                       const std::string& config_xml = "");
  ~Participant();
  Participant(const Participant&) = delete;
  Participant& operator=(const Participant&) = delete;

  dds_entity_t handle() const { return participant_; }
  dds_domainid_t domain_id() const { return domain_id_; }

  // The participant's topic entity for `name`, created on first use. Throws
  // DdsError when the name is already used with another type. Thread-safe.
  dds_entity_t FindOrCreateTopic(const dds_topic_descriptor_t* descriptor,
                                 const std::string& name);

 private:
  struct TopicEntry {
    dds_entity_t topic;
    const dds_topic_descriptor_t* descriptor;
  };

  dds_entity_t domain_ = 0;  // only when created from config_xml
  dds_entity_t participant_ = 0;
  dds_domainid_t domain_id_ = DDS_DOMAIN_DEFAULT;
  std::mutex topics_mutex_;
  std::map<std::string, TopicEntry> topics_;
};

struct ReaderStats {
  uint64_t received = 0;         // samples with valid_data taken from the reader
  uint64_t invalid = 0;          // of those, dropped by TopicTraits<T>::Validate
  uint64_t callback_errors = 0;  // callbacks that threw (caught, logged)
  uint64_t take_errors = 0;      // dds_take / dds_return_loan failures
  uint64_t delivered() const { return received - invalid; }
};

// Where a Reader runs its callback.
enum class Dispatch {
  // On Cyclone's thread (see the header comment): lowest latency.
  kListener,
  // On a thread owned by the Reader, woken by the listener: one thread hop
  // more, but the callback never runs inside a Write() or a Cyclone thread.
  kOwnThread,
};

struct ReaderOptions {
  Dispatch dispatch = Dispatch::kListener;
};

// EMLOC_DDS_DOMAIN (0..232) when set, DDS_DOMAIN_DEFAULT otherwise; lets tests,
// benchmarks and their helper processes share a private domain. Throws
// std::invalid_argument when the variable is set but not a valid domain id.
dds_domainid_t DomainFromEnvironment();

namespace detail {

dds_entity_t CreateWriterEntity(Participant& participant, const dds_topic_descriptor_t* descriptor,
                                const std::string& topic_name, const QosProfile& qos);
dds_entity_t CreateReaderEntity(Participant& participant, const dds_topic_descriptor_t* descriptor,
                                const std::string& topic_name, const QosProfile& qos,
                                const dds_listener_t* listener);
// Deletes a writer/reader entity, logging (not throwing) on failure.
void DeleteEntity(dds_entity_t entity, const char* what, const std::string& topic_name);
// 0 (and a log line) when the status cannot be read.
uint32_t PublicationMatched(dds_entity_t writer, const std::string& topic_name);
uint32_t SubscriptionMatched(dds_entity_t reader, const std::string& topic_name);
// Polls `count` until it reaches n or the timeout expires.
bool WaitForCount(const std::function<uint32_t()>& count, size_t n,
                  std::chrono::milliseconds timeout);

// The untyped part of a Reader: counters and the rate-limited log, shared
// between the owner thread (stats()) and the listener thread.
struct ReaderCore {
  explicit ReaderCore(std::string topic) : topic_name(std::move(topic)) {}
  void CountInvalid(const std::string& why);
  void CountCallbackError(const std::string& what);
  void CountTakeError(const char* call, dds_return_t code);
  ReaderStats Snapshot() const;

  const std::string topic_name;
  std::atomic<uint64_t> received{0};
  std::atomic<uint64_t> invalid{0};
  std::atomic<uint64_t> callback_errors{0};
  std::atomic<uint64_t> take_errors{0};
  // Set by the owner just before deleting the reader: a callback still
  // draining then sees dds_take fail with "Bad Parameter" (Cyclone closes the
  // handle first, then waits for the callback), which is expected, not an error.
  std::atomic<bool> closing{false};
  RateLimitedLog log;
};

// Dispatch::kOwnThread: the listener only raises `pending`; `worker` takes.
struct ReaderWorker {
  std::mutex mutex;
  std::condition_variable cv;
  bool pending = false;
  bool stop = false;
  std::thread thread;
};

}  // namespace detail

// A typed data writer. Non-copyable, movable; a moved-from Writer may only be
// destroyed.
template <typename T>
class Writer {
 public:
  using Traits = TopicTraits<T>;

  // Throws DdsError when the topic, the QoS or the writer cannot be created.
  Writer(Participant& participant, const std::string& topic_name, const QosProfile& qos)
      : topic_name_(topic_name), log_(std::make_unique<RateLimitedLog>()) {
    writer_ = detail::CreateWriterEntity(participant, Traits::Descriptor(), topic_name, qos);
  }
  ~Writer() {
    if (writer_ > 0) detail::DeleteEntity(writer_, "writer", topic_name_);
  }
  Writer(Writer&& other) noexcept
      : topic_name_(std::move(other.topic_name_)),
        writer_(std::exchange(other.writer_, 0)),
        log_(std::move(other.log_)),
        write_errors_(other.write_errors_.load()) {}
  Writer& operator=(Writer&&) = delete;
  Writer(const Writer&) = delete;
  Writer& operator=(const Writer&) = delete;

  // Publishes without validating (the producer owns its samples). False and a
  // rate-limited log line when dds_write fails.
  bool Write(const T& sample) {
    const dds_return_t rc = dds_write(writer_, &sample);
    if (rc == DDS_RETCODE_OK) return true;
    ++write_errors_;
    log_->Log(LogLevel::kError, "dds_write", "dds",
              "dds_write on topic '" + topic_name_ + "' failed: " + RetcodeString(rc));
    return false;
  }

  // Validates first; an invalid sample is not written (false, logged).
  bool WriteChecked(const T& sample) {
    std::string why;
    if (!Traits::Validate(sample, &why)) {
      ++write_errors_;
      log_->Log(LogLevel::kError, "invalid:" + why.substr(0, why.find(':')), "dds",
                "not writing invalid sample on topic '" + topic_name_ + "': " + why);
      return false;
    }
    return Write(sample);
  }

  // Blocks until every matched reliable reader acknowledged all samples
  // written so far, or the timeout expires (false).
  bool WaitForAcks(std::chrono::milliseconds timeout) {
    const dds_return_t rc = dds_wait_for_acks(writer_, DDS_MSECS(timeout.count()));
    if (rc == DDS_RETCODE_OK) return true;
    if (rc != DDS_RETCODE_TIMEOUT) {
      Log(LogLevel::kWarn, "dds",
          "dds_wait_for_acks on topic '" + topic_name_ + "': " + RetcodeString(rc));
    }
    return false;
  }

  uint32_t MatchedReaders() const { return detail::PublicationMatched(writer_, topic_name_); }

  // True once at least n readers are matched; false on timeout.
  bool WaitForReaders(size_t n, std::chrono::milliseconds timeout) const {
    return detail::WaitForCount([this] { return MatchedReaders(); }, n, timeout);
  }

  dds_entity_t handle() const { return writer_; }
  const std::string& topic_name() const { return topic_name_; }
  uint64_t write_errors() const { return write_errors_.load(); }

 private:
  std::string topic_name_;
  dds_entity_t writer_ = 0;
  std::unique_ptr<RateLimitedLog> log_;
  std::atomic<uint64_t> write_errors_{0};
};

// A typed data reader delivering every valid sample to a callback.
// Non-copyable, movable (the listener state lives on the heap); a moved-from
// Reader may only be destroyed.
template <typename T>
class Reader {
 public:
  using Traits = TopicTraits<T>;
  // Runs on a Cyclone thread (see the header comment). The sample is a
  // loan, valid only during the call: copy what you keep.
  using Callback = std::function<void(const T&, const dds_sample_info_t&)>;

  // Throws DdsError when the topic, the listener or the reader cannot be
  // created, std::invalid_argument for an empty callback.
  Reader(Participant& participant, const std::string& topic_name, const QosProfile& qos,
         Callback on_sample, ReaderOptions options = {})
      : state_(std::make_unique<State>(topic_name, std::move(on_sample))) {
    if (!state_->callback) throw std::invalid_argument("Reader on '" + topic_name + "': empty callback");
    if (options.dispatch == Dispatch::kOwnThread) state_->worker = std::make_unique<detail::ReaderWorker>();
    dds_listener_t* listener = dds_create_listener(state_.get());
    if (listener == nullptr) throw DdsError("dds_create_listener", topic_name, DDS_RETCODE_OUT_OF_RESOURCES);
    dds_lset_data_available(listener, state_->worker ? &Reader::WakeWorker : &Reader::OnDataAvailable);
    try {
      reader_ = detail::CreateReaderEntity(participant, Traits::Descriptor(), topic_name, qos,
                                           listener);
    } catch (...) {
      dds_delete_listener(listener);
      throw;
    }
    // The reader copied the listener.
    dds_delete_listener(listener);
    if (state_->worker) {
      try {
        state_->worker->thread = std::thread(&Reader::WorkerLoop, reader_, state_.get());
      } catch (const std::system_error& e) {
        detail::DeleteEntity(reader_, "reader", topic_name);
        throw DdsError("Reader on '" + topic_name + "': cannot start its thread: " + e.what());
      }
    }
  }

  ~Reader() {
    if (reader_ <= 0) return;  // moved from
    state_->closing = true;
    if (state_->worker) {
      // The worker first: after the join nothing takes from the reader.
      {
        std::lock_guard<std::mutex> lock(state_->worker->mutex);
        state_->worker->stop = true;
      }
      state_->worker->cv.notify_all();
      if (state_->worker->thread.joinable()) state_->worker->thread.join();
    }
    // Then the entity: dds_delete waits for a listener call in progress and no
    // new one starts, so the state is unused when unique_ptr frees it.
    detail::DeleteEntity(reader_, "reader", state_->topic_name);
  }
  Reader(Reader&& other) noexcept
      : state_(std::move(other.state_)), reader_(std::exchange(other.reader_, 0)) {}
  Reader& operator=(Reader&&) = delete;
  Reader(const Reader&) = delete;
  Reader& operator=(const Reader&) = delete;

  ReaderStats stats() const { return state_->Snapshot(); }

  uint32_t MatchedWriters() const {
    return detail::SubscriptionMatched(reader_, state_->topic_name);
  }

  // True once at least n writers are matched; false on timeout.
  bool WaitForWriters(size_t n, std::chrono::milliseconds timeout) const {
    return detail::WaitForCount([this] { return MatchedWriters(); }, n, timeout);
  }

  dds_entity_t handle() const { return reader_; }
  const std::string& topic_name() const { return state_->topic_name; }

 private:
  struct State : detail::ReaderCore {
    State(const std::string& topic, Callback cb) : ReaderCore(topic), callback(std::move(cb)) {}
    Callback callback;
    std::unique_ptr<detail::ReaderWorker> worker;  // Dispatch::kOwnThread only
  };

  // Samples taken per dds_take call; the loop drains the reader.
  static constexpr int32_t kBatch = 16;

  static void OnDataAvailable(dds_entity_t reader, void* arg) noexcept {
    auto* state = static_cast<State*>(arg);
    try {
      TakeAll(reader, state);
    } catch (const std::exception& e) {
      state->CountCallbackError(std::string("listener: ") + e.what());
    } catch (...) {
      state->CountCallbackError("listener: unknown exception");
    }
  }

  // Dispatch::kOwnThread listener: no DDS call, no user code, just a wake-up.
  static void WakeWorker(dds_entity_t, void* arg) noexcept {
    auto* state = static_cast<State*>(arg);
    {
      std::lock_guard<std::mutex> lock(state->worker->mutex);
      state->worker->pending = true;
    }
    state->worker->cv.notify_one();
  }

  static void WorkerLoop(dds_entity_t reader, State* state) noexcept {
    detail::ReaderWorker& worker = *state->worker;
    for (;;) {
      {
        std::unique_lock<std::mutex> lock(worker.mutex);
        worker.cv.wait(lock, [&] { return worker.pending || worker.stop; });
        if (worker.stop) return;
        worker.pending = false;
      }
      // Samples that arrive while this drains raise `pending` again, so none
      // is left behind until the next sample.
      OnDataAvailable(reader, state);
    }
  }

  static void TakeAll(dds_entity_t reader, State* state) {
    for (;;) {
      void* samples[kBatch] = {};
      dds_sample_info_t infos[kBatch];
      // Null buffers: Cyclone loans its own samples, returned below.
      const dds_return_t n = dds_take(reader, samples, infos, kBatch, kBatch);
      if (n < 0) {
        state->CountTakeError("dds_take", n);
        return;
      }
      if (n == 0) return;
      for (int32_t i = 0; i < n; ++i) {
        if (!infos[i].valid_data) continue;  // dispose / unregister notifications
        Deliver(*static_cast<const T*>(samples[i]), infos[i], state);
      }
      const dds_return_t rc = dds_return_loan(reader, samples, n);
      if (rc != DDS_RETCODE_OK) state->CountTakeError("dds_return_loan", rc);
      if (n < kBatch) return;
    }
  }

  static void Deliver(const T& sample, const dds_sample_info_t& info, State* state) {
    ++state->received;
    std::string why;
    bool valid = false;
    try {
      valid = Traits::Validate(sample, &why);
    } catch (const std::exception& e) {
      why = std::string("validator threw: ") + e.what();
    } catch (...) {
      why = "validator threw an unknown exception";
    }
    if (!valid) {
      state->CountInvalid(why);
      return;
    }
    try {
      state->callback(sample, info);
    } catch (const std::exception& e) {
      state->CountCallbackError(e.what());
    } catch (...) {
      state->CountCallbackError("unknown exception");
    }
  }

  std::unique_ptr<State> state_;
  dds_entity_t reader_ = 0;
};

// The current state of a keyed topic: a reader without callback that keeps the last sample of
// every instance and reads (never takes) the alive ones, e.g. who is alive on a presence topic
// (QosProfile::Presence). An instance is not alive once its writers are gone: unregistered,
// disposed, or their liveliness lease lapsed because the writing process stopped or died.
// Threading: ReadAlive() from one thread at a time.
template <typename T>
class StateReader {
 public:
  using Traits = TopicTraits<T>;

  // Throws DdsError when the topic or the reader cannot be created.
  StateReader(Participant& participant, const std::string& topic_name, const QosProfile& qos)
      : core_(std::make_unique<detail::ReaderCore>(topic_name)) {
    reader_ = detail::CreateReaderEntity(participant, Traits::Descriptor(), topic_name, qos, nullptr);
  }
  ~StateReader() {
    if (reader_ > 0) detail::DeleteEntity(reader_, "reader", core_->topic_name);
  }
  StateReader(StateReader&& other) noexcept
      : core_(std::move(other.core_)), reader_(std::exchange(other.reader_, 0)) {}
  StateReader& operator=(StateReader&&) = delete;
  StateReader(const StateReader&) = delete;
  StateReader& operator=(const StateReader&) = delete;

  // Calls f(sample) for the newest valid sample of every alive instance (the sample is a loan,
  // valid during the call) and returns how many it called; invalid samples are counted in
  // stats() and skipped. At most kMaxInstances instances are read. Instances that are no longer
  // alive are taken out of the reader here, so the reader holds the alive instances plus those
  // that died since the last call.
  size_t ReadAlive(const std::function<void(const T&)>& f) {
    Take(DDS_NOT_ALIVE_DISPOSED_INSTANCE_STATE | DDS_NOT_ALIVE_NO_WRITERS_INSTANCE_STATE);
    std::vector<void*>& samples = LoanSlots();
    // dds_read never removes samples; loans of Cyclone's own buffers, returned below.
    const dds_return_t n = dds_read_mask(reader_, samples.data(), infos_.data(), kMaxInstances, kMaxInstances,
                                         DDS_ANY_SAMPLE_STATE | DDS_ANY_VIEW_STATE | DDS_ALIVE_INSTANCE_STATE);
    if (n < 0) {
      core_->CountTakeError("dds_read_mask", n);
      return 0;
    }
    size_t called = 0;
    for (int32_t i = 0; i < n; ++i) {
      if (!infos_[i].valid_data) continue;
      const T& sample = *static_cast<const T*>(samples[i]);
      ++core_->received;
      std::string why;
      if (!Traits::Validate(sample, &why)) {
        core_->CountInvalid(why);
        continue;
      }
      f(sample);
      ++called;
    }
    if (n > 0) {
      const dds_return_t rc = dds_return_loan(reader_, samples.data(), n);
      if (rc != DDS_RETCODE_OK) core_->CountTakeError("dds_return_loan", rc);
    }
    return called;
  }

  ReaderStats stats() const { return core_->Snapshot(); }
  uint32_t MatchedWriters() const { return detail::SubscriptionMatched(reader_, core_->topic_name); }
  dds_entity_t handle() const { return reader_; }

  static constexpr int32_t kMaxInstances = 4096;

 private:
  // Takes (and drops) every sample of the instances in `instance_states`.
  void Take(uint32_t instance_states) {
    for (;;) {
      std::vector<void*>& samples = LoanSlots();
      const dds_return_t n = dds_take_mask(reader_, samples.data(), infos_.data(), kMaxInstances, kMaxInstances,
                                           DDS_ANY_SAMPLE_STATE | DDS_ANY_VIEW_STATE | instance_states);
      if (n <= 0) {
        if (n < 0) core_->CountTakeError("dds_take_mask", n);
        return;
      }
      const dds_return_t rc = dds_return_loan(reader_, samples.data(), n);
      if (rc != DDS_RETCODE_OK) core_->CountTakeError("dds_return_loan", rc);
      if (n < kMaxInstances) return;
    }
  }

  // Null slots for a loan of kMaxInstances samples. Every call on this reader asks for the same
  // count: Cyclone 0.10 caches its loan buffer per reader and, seen here, fills as many slots as
  // the largest loan it handed out before, so a smaller array after a larger loan overflows.
  std::vector<void*>& LoanSlots() {
    std::fill(samples_.begin(), samples_.end(), nullptr);
    return samples_;
  }

  std::vector<void*> samples_ = std::vector<void*>(kMaxInstances, nullptr);
  std::vector<dds_sample_info_t> infos_ = std::vector<dds_sample_info_t>(kMaxInstances);

  std::unique_ptr<detail::ReaderCore> core_;
  dds_entity_t reader_ = 0;
};

}  // namespace emloc::runtime
