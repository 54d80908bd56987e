// ctr_common real-time plumbing for the compiled 1 kHz ticks (the controller's and the simulated driver's).
//
// Header-only; no Python, no GIL.  Three threads per real-time node, none of which waits for another:
//   * RtLoop: the tick, under SCHED_FIFO, sleeping with clock_nanosleep on absolute CLOCK_MONOTONIC deadlines;
//   * Taker: the middleware's new-message callback of each real-time subscription takes the message itself
//     (rcl_take into its C struct), validates it and writes a hand-over slot per input that the tick reads with
//     try_lock (realtime_tools' RealtimeBuffer pattern: the tick never blocks on it; a busy slot is read at the
//     next tick); a taker thread takes what a callback could not and sweeps every subscription at 50 Hz;
//   * JointStatePublisher: the tick leaves the newest sample in a slot (try_lock) and posts a semaphore; the
//     publisher thread calls rcl_publish.  A DDS call that blocks (a participant leaving the graph held the
//     writers for 0.3-2 s) therefore stalls neither the tick nor the takes; samples the publisher could not send
//     in time are counted as overwritten, never lost silently.
// The rcl entities (node, subscriptions, publishers) belong to the rclpy node that created them; their
// addresses come from rclpy's handle.pointer.  Every thread here must be stopped before the node is destroyed.
// Times: stamps and ages on CLOCK_REALTIME (= ROS time without simulated time), deadlines on CLOCK_MONOTONIC.
#pragma once

#include <pthread.h>
#include <sched.h>
#include <semaphore.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <ctime>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <utility>
#include <string>
#include <thread>
#include <vector>

#include <rcl/rcl.h>
#include <rcutils/error_handling.h>
#include <rmw/rmw.h>
#include <rmw/serialized_message.h>
#include <rosidl_runtime_c/message_type_support_struct.h>
#include <rosidl_runtime_c/primitives_sequence_functions.h>
#include <rosidl_runtime_c/string_functions.h>
#include <sensor_msgs/msg/joint_state.h>

#include "ctr_common/tap.hpp"

namespace ctr_rt {

constexpr int kJoints = 6;
// record taps of the 1 kHz JointStates: 8 s of messages of up to 488 CDR bytes (a 6-joint JointState with
// names and three arrays is ~330), 4 MiB each
constexpr uint32_t kTapSlots = 8192;
constexpr uint32_t kTapSlotSize = 512;

inline double realtime_now() {
  timespec ts;
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

inline double monotonic_now() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

inline double stamp_seconds(const builtin_interfaces__msg__Time& t) {
  return static_cast<double>(t.sec) + 1e-9 * static_cast<double>(t.nanosec);
}

inline void set_stamp(builtin_interfaces__msg__Time& t, double s) {
  double sec = std::floor(s);
  t.sec = static_cast<int32_t>(sec);
  uint32_t ns = static_cast<uint32_t>(std::llround((s - sec) * 1e9));
  if (ns >= 1000000000u) {
    ns -= 1000000000u;
    t.sec += 1;
  }
  t.nanosec = ns;
}

// The node's clock (rclpy's node.get_clock().handle.pointer): ROS time, which follows /clock under use_sim_time
// (a replayed bag) and is the system clock otherwise.  Without a clock: CLOCK_REALTIME.  rcl reads the override
// time atomically, so any thread may ask.
class NodeClock {
 public:
  void set(uintptr_t clock) { clock_ = reinterpret_cast<rcl_clock_t*>(clock); }
  double now() const {
    if (clock_) {
      rcl_time_point_value_t ns = 0;
      if (rcl_clock_get_now(clock_, &ns) == RCL_RET_OK) return 1e-9 * static_cast<double>(ns);
      rcutils_reset_error();
    }
    return realtime_now();
  }

 private:
  rcl_clock_t* clock_ = nullptr;
};

// The calling thread under SCHED_FIFO at prio (> 0); "off" for prio <= 0; the refusal's text otherwise.
inline std::string set_fifo(int prio) {
  if (prio <= 0) return "off";
  sched_param sp{};
  sp.sched_priority = prio;
  int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
  if (rc == 0) return "SCHED_FIFO " + std::to_string(prio);
  return std::string("refused (") + std::strerror(rc) + "); normal priority";
}

// Name the calling thread (15 characters at most; /proc/<pid>/task/<tid>/comm shows it).
inline void name_thread(const std::string& name) { pthread_setname_np(pthread_self(), name.substr(0, 15).c_str()); }

// A named thread under SCHED_FIFO at priority (> 0; else normal scheduling) running body.
template <class F>
inline std::thread start_thread(const std::string& name, int priority, F body) {
  return std::thread([name, priority, body] {
    name_thread(name);
    if (priority > 0) set_fifo(priority);
    body();
  });
}

// The calling thread at nice value `nice` (Linux: per thread).
inline void set_nice(int nice) { setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), nice); }

// A dropped input's cause (the keys of ctr_common.validate.InputError: stale, future, no_stamp, bad_size, ...).
struct DropRecord {
  uint64_t count = 0;
  std::string detail;
};

// Drop and accept counts per input topic and cause; written by the taker and the tick, read by Python at 1 Hz.
// The tick only calls it through try_count (never blocks): a count it could not write is kept for later.
class DropCounts {
 public:
  void drop(const std::string& topic, const std::string& cause, const std::string& detail) {
    std::lock_guard<std::mutex> lk(m_);
    auto& r = drops_[topic][cause];
    r.count += 1;
    r.detail = detail;
  }
  void ok(const std::string& topic, uint64_t n = 1) {
    std::lock_guard<std::mutex> lk(m_);
    accepted_[topic] += n;
  }
  // {topic: {cause: (count, detail)}}, {topic: accepted}
  void snapshot(std::map<std::string, std::map<std::string, DropRecord>>& drops,
                std::map<std::string, uint64_t>& accepted) {
    std::lock_guard<std::mutex> lk(m_);
    drops = drops_;
    accepted = accepted_;
  }

 private:
  std::mutex m_;
  std::map<std::string, std::map<std::string, DropRecord>> drops_;
  std::map<std::string, uint64_t> accepted_;
};

// Stamp checks of ctr_common.validate.check_stamp; returns the cause ("" when fine) and fills detail.
inline const char* check_stamp(double stamp, double now, double max_age, double max_future, std::string& detail) {
  if (!std::isfinite(stamp) || stamp <= 0.0) {
    detail = "header stamp is zero or invalid";
    return "no_stamp";
  }
  double age = now - stamp;
  char buf[128];
  if (age > max_age) {
    std::snprintf(buf, sizeof buf, "stamp is %.1f ms old (limit %.1f ms)", age * 1e3, max_age * 1e3);
    detail = buf;
    return "stale";
  }
  if (age < -max_future) {
    std::snprintf(buf, sizeof buf, "stamp is %.1f ms in the future (limit %.1f ms)", -age * 1e3, max_future * 1e3);
    detail = buf;
    return "future";
  }
  return "";
}

// A fixed-rate loop on its own thread: tick(n, t_real) every period, n >= 1 the periods since the previous call
// (a late tick skips forward: no burst), t_real the wake-up instant on the node's clock [s] (NodeClock).  Tick times
// (CLOCK_MONOTONIC [s]) of the last ~2 s are kept for ctr_common.deadline.window_stats, and every period over
// gap_s with its time, for the soak's gap criterion.
class RtLoop {
 public:
  using Tick = std::function<void(int, double)>;
  static constexpr size_t kRing = 4096;
  static constexpr size_t kGaps = 512;
  static constexpr size_t kBins = 2000;       // period histogram: 10 us bins up to 20 ms, then one overflow bin
  static constexpr double kBin = 1e-5;        // [s]

  RtLoop() : times_(kRing), gap_t_(kGaps), gap_len_(kGaps), hist_(kBins + 1) {
    for (auto& x : times_) x.store(NAN, std::memory_order_relaxed);
    for (auto& x : hist_) x.store(0, std::memory_order_relaxed);
  }
  ~RtLoop() { stop(); }

  void start(double period, int priority, int max_catchup, Tick tick, double gap_s = 0.005,
             const NodeClock* clock = nullptr, const std::string& name = "rt-tick") {
    clock_ = clock;
    name_ = name;
    if (running_.load()) return;
    period_ = period;
    max_catchup_ = max_catchup < 1 ? 1 : max_catchup;
    gap_s_ = gap_s;
    tick_ = std::move(tick);
    stop_.store(false);
    running_.store(true);
    thread_ = std::thread([this, priority] { run(priority); });
  }

  void stop() {
    stop_.store(true);
    if (thread_.joinable()) thread_.join();
    running_.store(false);
  }

  bool running() const { return running_.load(); }
  std::string realtime() {
    std::lock_guard<std::mutex> lk(m_);
    return realtime_;
  }
  uint64_t late_ticks() const { return late_.load(); }
  uint64_t lost_periods() const { return lost_.load(); }
  uint64_t ticks() const { return k_.load(); }
  uint64_t errors() const { return errors_.load(); }
  double max_period() const { return max_period_.load(); }
  double first_tick() const { return first_.load(); }
  // periods over 1.1 periods since start (a late tick: the loop criterion's count)
  uint64_t late_periods() const { return late_periods_.load(); }
  // counts of the periods since start in kBin bins (the last bin: everything from kBins * kBin on)
  std::vector<uint64_t> histogram() const {
    std::vector<uint64_t> h(hist_.size());
    for (size_t i = 0; i < h.size(); ++i) h[i] = hist_[i].load(std::memory_order_relaxed);
    return h;
  }
  double period() const { return period_; }

  // tick times of the ring, oldest first (monotonic [s]), at most the last max_ticks; NaN-free
  std::vector<double> tick_times(size_t max_ticks = kRing - 1) const {
    uint64_t k = k_.load(std::memory_order_acquire);
    size_t m = static_cast<size_t>(std::min<uint64_t>(k, std::min(max_ticks, kRing - 1)));
    std::vector<double> out;
    out.reserve(m);
    for (uint64_t i = k - m; i < k; ++i) {
      double x = times_[i % kRing].load(std::memory_order_relaxed);
      if (std::isfinite(x)) out.push_back(x);
    }
    return out;
  }

  // (time [monotonic s] at the end of the gap, gap length [s]) of every period over gap_s, oldest first
  std::vector<std::pair<double, double>> gaps() const {
    uint64_t g = ngaps_.load(std::memory_order_acquire);
    size_t m = static_cast<size_t>(std::min<uint64_t>(g, kGaps));
    std::vector<std::pair<double, double>> out;
    for (uint64_t i = g - m; i < g; ++i)
      out.emplace_back(gap_t_[i % kGaps].load(std::memory_order_relaxed),
                       gap_len_[i % kGaps].load(std::memory_order_relaxed));
    return out;
  }

 private:
  void run(int priority) {
    name_thread(name_);
    {
      std::string rt = set_fifo(priority);
      std::lock_guard<std::mutex> lk(m_);
      realtime_ = rt;
    }
    const int64_t period_ns = static_cast<int64_t>(std::llround(period_ * 1e9));
    timespec now{};
    clock_gettime(CLOCK_MONOTONIC, &now);
    int64_t deadline = static_cast<int64_t>(now.tv_sec) * 1000000000LL + now.tv_nsec + period_ns;
    double prev = NAN;
    while (!stop_.load(std::memory_order_relaxed)) {
      timespec d{};
      d.tv_sec = static_cast<time_t>(deadline / 1000000000LL);
      d.tv_nsec = static_cast<long>(deadline % 1000000000LL);
      while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &d, nullptr) == EINTR) {
      }
      clock_gettime(CLOCK_MONOTONIC, &now);
      int64_t now_ns = static_cast<int64_t>(now.tv_sec) * 1000000000LL + now.tv_nsec;
      int64_t n = 1 + (now_ns - deadline) / period_ns;
      if (n < 1) n = 1;
      if (n > 1) late_.fetch_add(static_cast<uint64_t>(n - 1));
      if (n > max_catchup_) lost_.fetch_add(static_cast<uint64_t>(n - max_catchup_));
      deadline += n * period_ns;
      double t = 1e-9 * static_cast<double>(now_ns);
      uint64_t k = k_.load(std::memory_order_relaxed);
      times_[k % kRing].store(t, std::memory_order_relaxed);
      k_.store(k + 1, std::memory_order_release);
      if (!std::isfinite(prev)) first_.store(t);
      if (std::isfinite(prev)) {
        double dt = t - prev;
        size_t bin = std::min(static_cast<size_t>(dt / kBin), kBins);
        hist_[bin].fetch_add(1, std::memory_order_relaxed);
        if (dt > 1.1 * period_) late_periods_.fetch_add(1, std::memory_order_relaxed);
        if (dt > max_period_.load(std::memory_order_relaxed)) max_period_.store(dt);
        if (dt > gap_s_) {
          uint64_t g = ngaps_.load(std::memory_order_relaxed);
          gap_t_[g % kGaps].store(t, std::memory_order_relaxed);
          gap_len_[g % kGaps].store(dt, std::memory_order_relaxed);
          ngaps_.store(g + 1, std::memory_order_release);
        }
      }
      prev = t;
      try {
        tick_(static_cast<int>(std::min<int64_t>(n, max_catchup_)), clock_ ? clock_->now() : realtime_now());
      } catch (...) {
        errors_.fetch_add(1);
      }
    }
  }

  double period_ = 1e-3;
  std::string name_;
  const NodeClock* clock_ = nullptr;
  int max_catchup_ = 50;
  double gap_s_ = 0.005;
  Tick tick_;
  std::thread thread_;
  std::atomic<bool> stop_{false}, running_{false};
  std::mutex m_;
  std::string realtime_ = "not started";
  std::vector<std::atomic<double>> times_;
  std::atomic<uint64_t> k_{0}, late_{0}, lost_{0}, errors_{0}, ngaps_{0};
  std::atomic<double> max_period_{0.0}, first_{NAN};
  std::atomic<uint64_t> late_periods_{0};
  std::vector<std::atomic<double>> gap_t_, gap_len_;
  std::vector<std::atomic<uint64_t>> hist_;
};

// A hand-over slot between a writer that may wait and a real-time reader that must not (RealtimeBuffer):
// write() locks; try_read() copies the newest value when the lock is free and it changed.
template <class T>
class Slot {
 public:
  void write(const T& v) {
    std::lock_guard<std::mutex> lk(m_);
    value_ = v;
    seq_ += 1;
  }
  // true when a value newer than *seen was copied into out
  bool try_read(T& out, uint64_t& seen) {
    std::unique_lock<std::mutex> lk(m_, std::try_to_lock);
    if (!lk.owns_lock() || seq_ == seen) return false;
    out = value_;
    seen = seq_;
    return true;
  }
  // the real-time side writing (never waits): false when the reader holds the lock
  bool try_write(const T& v) {
    std::unique_lock<std::mutex> lk(m_, std::try_to_lock);
    if (!lk.owns_lock()) return false;
    value_ = v;
    seq_ += 1;
    return true;
  }
  T read() {
    std::lock_guard<std::mutex> lk(m_);
    return value_;
  }
  uint64_t seq() {
    std::lock_guard<std::mutex> lk(m_);
    return seq_;
  }

 private:
  std::mutex m_;
  T value_{};
  uint64_t seq_ = 0;
};

// One sample of a 6-joint sensor_msgs/JointState.
struct JointSample {
  double stamp = 0.0;  // [s] CLOCK_REALTIME
  std::array<double, kJoints> position{}, velocity{}, effort{};
};

// Fill a JointState C struct with the joint names (once) and the sample's fields (has_*: which arrays).
class JointStateMsg {
 public:
  JointStateMsg(const std::vector<std::string>& names, bool pos, bool vel, bool eff) : pos_(pos), vel_(vel), eff_(eff) {
    sensor_msgs__msg__JointState__init(&msg_);
    rosidl_runtime_c__String__Sequence__init(&msg_.name, names.size());
    for (size_t i = 0; i < names.size(); ++i) rosidl_runtime_c__String__assign(&msg_.name.data[i], names[i].c_str());
    if (pos) rosidl_runtime_c__double__Sequence__init(&msg_.position, names.size());
    if (vel) rosidl_runtime_c__double__Sequence__init(&msg_.velocity, names.size());
    if (eff) rosidl_runtime_c__double__Sequence__init(&msg_.effort, names.size());
  }
  ~JointStateMsg() { sensor_msgs__msg__JointState__fini(&msg_); }
  JointStateMsg(const JointStateMsg&) = delete;
  JointStateMsg& operator=(const JointStateMsg&) = delete;

  // The exact length [bytes] of this message's CDR (XCDR1, with its 4-byte encapsulation header), as a writer
  // puts it on the wire.  rmw_serialize reports its size estimate instead, which for an empty double sequence at
  // the end counts the 8-byte alignment its elements would have needed (servo_jv: 180 bytes for a 176-byte
  // message; a strict reader such as rosbags refuses the 4 trailing bytes).  CDR: each primitive aligned to its
  // size from the start of the body, a string as a uint32 length (its NUL included) and its bytes, a sequence as
  // a uint32 count and its elements.
  size_t cdr_size() const {
    auto align = [](size_t o, size_t a) { return (o + a - 1) / a * a; };
    size_t o = 8;  // header.stamp: sec, nanosec
    auto str = [&](const rosidl_runtime_c__String& x) { o = align(o, 4) + 4 + x.size + 1; };
    str(msg_.header.frame_id);
    o = align(o, 4) + 4;
    for (size_t i = 0; i < msg_.name.size; ++i) str(msg_.name.data[i]);
    for (const rosidl_runtime_c__double__Sequence* q : {&msg_.position, &msg_.velocity, &msg_.effort}) {
      o = align(o, 4) + 4;
      if (q->size) o = align(o, 8) + 8 * q->size;
    }
    return 4 + o;
  }

  sensor_msgs__msg__JointState* fill(const JointSample& s) {
    set_stamp(msg_.header.stamp, s.stamp);
    for (size_t i = 0; i < msg_.name.size && i < static_cast<size_t>(kJoints); ++i) {
      if (pos_) msg_.position.data[i] = s.position[i];
      if (vel_) msg_.velocity.data[i] = s.velocity[i];
      if (eff_) msg_.effort.data[i] = s.effort[i];
    }
    return &msg_;
  }

 private:
  sensor_msgs__msg__JointState msg_{};
  bool pos_, vel_, eff_;
};

// The publishing thread of a real-time node: channels of 6-joint JointStates, each with its rcl publisher.
// offer() is the tick's side (never waits); the thread publishes each channel's newest sample.
class JointStatePublisher {
 public:
  struct Channel {
    rcl_publisher_t* pub = nullptr;
    std::unique_ptr<JointStateMsg> msg;
    std::mutex m;
    JointSample pending;
    bool has = false;
    std::atomic<uint64_t> offered{0}, published{0}, overwritten{0}, busy{0}, errors{0};
    std::string topic;
    // with a record tap (tap.hpp): the message serialized once, sent with rcl_publish_serialized_message and
    // the same bytes written into the tap
    std::unique_ptr<TapWriter> tap;
    rmw_serialized_message_t serialized = rmw_get_zero_initialized_serialized_message();
    size_t cdr_size = 0;  // the channel's exact CDR length (names and array sizes are fixed at add())
  };

  JointStatePublisher() { sem_init(&sem_, 0, 0); }
  ~JointStatePublisher() {
    stop();
    for (auto& c : channels_)
      if (c->serialized.buffer && rmw_serialized_message_fini(&c->serialized) != RMW_RET_OK) rcutils_reset_error();
    sem_destroy(&sem_);
  }

  // Give channel i a record tap, the shared-memory object ``name`` (before start(); ``topic`` its fully
  // qualified name for the tap's header).  std::exception when it cannot be created.
  void enable_tap(int i, const std::string& name, const std::string& topic, uint32_t n_slots, uint32_t slot_size) {
    Channel& c = *channels_.at(static_cast<size_t>(i));
    rcutils_allocator_t alloc = rcutils_get_default_allocator();
    if (!c.serialized.buffer && rmw_serialized_message_init(&c.serialized, slot_size, &alloc) != RMW_RET_OK) {
      rcutils_reset_error();
      throw std::runtime_error("tap: cannot allocate the serialization buffer");
    }
    c.cdr_size = c.msg->cdr_size();
    c.tap = std::make_unique<TapWriter>(name, topic, "sensor_msgs/msg/JointState", n_slots, slot_size);
  }

  // Add a channel before start(); returns its index.
  int add(const std::string& topic, uintptr_t publisher, const std::vector<std::string>& names, bool pos, bool vel,
          bool eff) {
    auto c = std::make_unique<Channel>();
    c->pub = reinterpret_cast<rcl_publisher_t*>(publisher);
    c->msg = std::make_unique<JointStateMsg>(names, pos, vel, eff);
    c->topic = topic;
    channels_.push_back(std::move(c));
    return static_cast<int>(channels_.size()) - 1;
  }

  // Record taps for the channels named in ``taps`` (channel topic -> (shared-memory name, fully qualified
  // topic)), before start(); a name that matches no channel is refused (std::invalid_argument).
  void enable_taps(const std::map<std::string, std::pair<std::string, std::string>>& taps, uint32_t n_slots,
                   uint32_t slot_size) {
    for (const auto& [topic, where] : taps) {
      size_t i = 0;
      while (i < channels_.size() && channels_[i]->topic != topic) ++i;
      if (i == channels_.size()) throw std::invalid_argument("tap: no real-time publisher of " + topic);
      enable_tap(static_cast<int>(i), where.first, where.second, n_slots, slot_size);
    }
  }

  void start(int priority, const std::string& name = "rt-publish") {
    stop_.store(false);
    thread_ = start_thread(name, priority, [this] { run(); });
  }
  void stop() {
    stop_.store(true);
    sem_post(&sem_);
    if (thread_.joinable()) thread_.join();
  }

  // The tick's side: leave the sample for channel i (false: the publisher thread held the slot, sample dropped
  // and counted as busy).
  bool offer(int i, const JointSample& s) {
    Channel& c = *channels_[static_cast<size_t>(i)];
    c.offered.fetch_add(1, std::memory_order_relaxed);
    std::unique_lock<std::mutex> lk(c.m, std::try_to_lock);
    if (!lk.owns_lock()) {
      c.busy.fetch_add(1, std::memory_order_relaxed);
      return false;
    }
    if (c.has) c.overwritten.fetch_add(1, std::memory_order_relaxed);
    c.pending = s;
    c.has = true;
    lk.unlock();
    sem_post(&sem_);
    return true;
  }

  size_t size() const { return channels_.size(); }
  Channel& channel(size_t i) { return *channels_[i]; }

 private:
  void run() {
    while (!stop_.load()) {
      timespec ts{};
      clock_gettime(CLOCK_REALTIME, &ts);
      ts.tv_nsec += 50000000L;
      if (ts.tv_nsec >= 1000000000L) {
        ts.tv_nsec -= 1000000000L;
        ts.tv_sec += 1;
      }
      if (sem_timedwait(&sem_, &ts) != 0) continue;
      for (auto& cp : channels_) {
        Channel& c = *cp;
        JointSample s;
        {
          std::lock_guard<std::mutex> lk(c.m);
          if (!c.has) continue;
          s = c.pending;
          c.has = false;
        }
        bool ok;
        if (c.tap) {
          static const rosidl_message_type_support_t* ts = ROSIDL_GET_MSG_TYPE_SUPPORT(sensor_msgs, msg, JointState);
          ok = rmw_serialize(c.msg->fill(s), ts, &c.serialized) == RMW_RET_OK;
          if (ok && c.cdr_size <= c.serialized.buffer_length)
            c.serialized.buffer_length = c.cdr_size;   // the exact message, not rmw's size estimate
          ok = ok && rcl_publish_serialized_message(c.pub, &c.serialized, nullptr) == RCL_RET_OK;
          if (ok) {
            timespec now{};
            clock_gettime(CLOCK_REALTIME, &now);
            c.tap->write(c.serialized.buffer, c.serialized.buffer_length,
                         static_cast<int64_t>(now.tv_sec) * 1000000000LL + now.tv_nsec);
          }
        } else {
          ok = rcl_publish(c.pub, c.msg->fill(s), nullptr) == RCL_RET_OK;
        }
        if (ok) {
          c.published.fetch_add(1, std::memory_order_relaxed);
        } else {
          c.errors.fetch_add(1, std::memory_order_relaxed);
          rcutils_reset_error();
        }
      }
    }
  }

  std::vector<std::unique_ptr<Channel>> channels_;
  sem_t sem_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
};

// The taking side of a real-time node.  Each subscription's middleware callback (rcl's on-new-message event,
// the one rclpy's EventsExecutor uses) takes what arrived itself, on the middleware's receive thread, with
// non-blocking rcl_take calls, and runs the handler (validation, hand-over into a slot): a 1 kHz input costs no
// thread wake-up of its own.  Taking inside the data-available callback is DDS's own idiom (the reader's mutex is
// recursive).  The handlers run one at a time (one mutex): the callback only try-locks it, so a callback never
// waits for the taker thread (which may itself wait for a reader's mutex held by the receive thread: that order
// would deadlock); when it finds the mutex held it flags its subscription and posts the taker thread, which takes
// it.  The taker thread also looks at every subscription every 20 ms (an event lost, or a message already queued
// when the callback was set).  A DDS call that blocks holds a receive thread or the taker thread, never the tick.
class Taker {
 public:
  using Handler = std::function<void(rcl_subscription_t*)>;
  Taker() { sem_init(&sem_, 0, 0); }
  ~Taker() {
    stop();
    sem_destroy(&sem_);
  }
  void add(uintptr_t subscription, Handler h) {
    auto e = std::make_unique<Entry>();
    e->sub = reinterpret_cast<rcl_subscription_t*>(subscription);
    e->handler = std::move(h);
    e->owner = this;
    entries_.push_back(std::move(e));
  }
  void start(uintptr_t /*context*/, int priority, const std::string& name = "rt-take") {
    stop_.store(false);
    thread_ = start_thread(name, priority, [this] { run(); });
    for (auto& e : entries_) {
      if (rcl_subscription_set_on_new_message_callback(e->sub, &Taker::on_new_message, e.get()) != RCL_RET_OK) {
        rcutils_reset_error();
        errors_.fetch_add(1);
      }
    }
  }
  // Unset the callbacks (rmw returns once a running callback has finished), then stop the thread (before the
  // subscriptions are destroyed).
  void stop() {
    if (!thread_.joinable()) return;
    for (auto& e : entries_)
      if (rcl_subscription_set_on_new_message_callback(e->sub, nullptr, nullptr) != RCL_RET_OK) rcutils_reset_error();
    stop_.store(true);
    sem_post(&sem_);
    thread_.join();
  }
  uint64_t wait_errors() const { return errors_.load(); }

 private:
  struct Entry {
    rcl_subscription_t* sub = nullptr;
    Handler handler;
    Taker* owner = nullptr;
    std::atomic<bool> pending{true};
  };

  static void on_new_message(const void* user_data, size_t) {
    auto* e = static_cast<Entry*>(const_cast<void*>(user_data));
    Taker* t = e->owner;
    e->pending.store(true, std::memory_order_release);
    std::unique_lock<std::mutex> lk(t->handling_, std::try_to_lock);
    if (!lk.owns_lock() || t->stop_.load()) {
      sem_post(&t->sem_);
      return;
    }
    if (e->pending.exchange(false, std::memory_order_acq_rel)) e->handler(e->sub);
  }

  void run() {
    while (!stop_.load()) {
      timespec ts{};
      clock_gettime(CLOCK_REALTIME, &ts);
      ts.tv_nsec += 20000000L;
      if (ts.tv_nsec >= 1000000000L) {
        ts.tv_nsec -= 1000000000L;
        ts.tv_sec += 1;
      }
      bool woken = sem_timedwait(&sem_, &ts) == 0;
      while (sem_trywait(&sem_) == 0) {  // one pass serves every post so far
      }
      if (stop_.load()) break;
      std::lock_guard<std::mutex> lk(handling_);
      for (auto& e : entries_)
        if (e->pending.exchange(false, std::memory_order_acq_rel) || !woken) e->handler(e->sub);
    }
  }

  std::vector<std::unique_ptr<Entry>> entries_;
  std::mutex handling_;  // one handler at a time (they share the node's drop counts and taker-side state)
  sem_t sem_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> errors_{0};
};

// Take every message waiting on sub into msg (a C struct of the subscription's type), calling f(msg) for each.
template <class Msg, class F>
inline int take_all(rcl_subscription_t* sub, Msg& msg, F f, int limit = 1000) {
  int n = 0;
  rmw_message_info_t info = rmw_get_zero_initialized_message_info();
  while (n < limit) {
    rcl_ret_t rc = rcl_take(sub, &msg, &info, nullptr);
    if (rc != RCL_RET_OK) {
      if (rc != RCL_RET_SUBSCRIPTION_TAKE_FAILED) rcutils_reset_error();
      break;
    }
    f(msg);
    ++n;
  }
  return n;
}

inline std::string c_str(const rosidl_runtime_c__String& s) { return std::string(s.data ? s.data : "", s.size); }

}  // namespace ctr_rt
