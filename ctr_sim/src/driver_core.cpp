// ctr_sim._driver_core: the simulated stage + tube-actuator driver's 1 kHz tick in C++ (ctr_sim.axes documents
// the model; ctr_sim.driver_node the node around it).
//
// DriverModel is the plant, position loop, backlash and limit model of every axis (ctr_sim.axes
// "Model", items 1-4); the closed-loop harness, the tests and the node all run this one implementation.
// DriverRt runs it at 1 kHz on a SCHED_FIFO thread of the driver node's process (ctr_common/rt.hpp): servo_jv and
// estop in through the taker thread, measured_js (and its decimated copy) and sim/true_js out through the
// publisher thread, so neither DDS nor the Python executor can hold the tick.  SI units: m, m/s, m/s^2, N, kg, s.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <std_msgs/msg/bool.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "ctr_common/rt.hpp"

namespace py = pybind11;
using ctr_rt::kJoints;

namespace {

constexpr double kPeriod = 1e-3;         // [s] the seed's 1 kHz position loop (seed 000 Sec. 6.1)
constexpr double kLimitTolerance = 1e-9;  // [m] a setpoint this close to a limit is at it (snapped, velocity 0)
constexpr double kContactTolerance = 1e-12;  // [m] a carriage this close to the motor's face touches it

struct AxisParams {
  double min = 0, max = 0, max_velocity = 0, max_acceleration = 0;  // robot.yaml joints [m, m/s, m/s^2]
  double mass = 0.5, damping = 20.0, force_limit = 50.0;           // [kg, N s/m, N]
  double kp = 0, ki = 0, kd = 0;                                    // [N/m, N/(m s), N s/m]
  double backlash = 0;                                              // [m] dead-band width h
};

struct Counts {
  uint64_t rejected_nonfinite = 0, rejected_unknown_joint = 0, rejected_malformed = 0, ignored_during_estop = 0,
           velocity_clamped = 0;
};

using Arr = std::array<double, kJoints>;

// The six-axis driver model (ctr_sim.axes.StageDriverModel wraps it; the model is documented there).
class DriverModel {
 public:
  DriverModel(const std::vector<std::string>& names, const std::vector<AxisParams>& axes, double command_timeout,
              const std::vector<double>& x0)
      : names_(names), command_timeout_(command_timeout) {
    if (names.size() != kJoints || axes.size() != kJoints || x0.size() != kJoints)
      throw std::invalid_argument("DriverModel: need 6 joint names, 6 axes and 6 initial positions");
    for (int i = 0; i < kJoints; ++i) {
      a_[i] = axes[i];
      x_sp_[i] = x_m_[i] = x_c_[i] = x0[i];
      t_cmd_[i] = -std::numeric_limits<double>::infinity();
      at_limit_[i] = x0[i] <= a_[i].min + kLimitTolerance || x0[i] >= a_[i].max - kLimitTolerance;
    }
  }

  int index(const std::string& n) const {
    for (int i = 0; i < kJoints; ++i)
      if (names_[i] == n) return i;
    return -1;
  }

  // One servo_jv message: joint names and velocities [m/s], arrival time t [s] on the model's clock (none: now).
  // Refused as a whole (counted, false) on an unknown or repeated name, mismatched lengths or a non-finite
  // value; ignored (counted) during estop; velocities beyond max_velocity are clamped (counted).  Joints not named
  // keep their previous command and its timeout clock.
  bool command(const std::vector<std::string>& names, const std::vector<double>& vel, std::optional<double> arrival) {
    double t = arrival ? *arrival : time_;
    if (vel.size() != names.size()) {
      counts_.rejected_malformed += 1;
      return false;
    }
    std::array<int, kJoints> idx{};
    if (names.size() > static_cast<size_t>(kJoints)) {
      counts_.rejected_malformed += 1;
      return false;
    }
    for (size_t k = 0; k < names.size(); ++k) {
      for (size_t j = 0; j < k; ++j)
        if (names[j] == names[k]) {
          counts_.rejected_malformed += 1;
          return false;
        }
    }
    for (size_t k = 0; k < names.size(); ++k) {
      idx[k] = index(names[k]);
      if (idx[k] < 0) {
        counts_.rejected_unknown_joint += 1;
        return false;
      }
    }
    return command_indexed(idx.data(), vel.data(), static_cast<int>(names.size()), t);
  }

  bool command_indexed(const int* idx, const double* vel, int n, double t) {
    bool finite = std::isfinite(t);
    for (int k = 0; k < n; ++k) finite = finite && std::isfinite(vel[k]);
    if (!finite) {
      counts_.rejected_nonfinite += 1;
      return false;
    }
    if (estop_) {
      counts_.ignored_during_estop += 1;
      return false;
    }
    for (int k = 0; k < n; ++k) {
      int i = idx[k];
      double v = vel[k];
      if (std::fabs(v) > a_[i].max_velocity) {
        counts_.velocity_clamped += 1;
        v = std::copysign(a_[i].max_velocity, v);
      }
      v_cmd_[i] = v;
      t_cmd_[i] = t;
    }
    return true;
  }

  // Engage / release the estop: every axis decelerates at max_acceleration to rest and holds; commands are
  // ignored while engaged and forgotten on release.
  void set_estop(bool on) {
    estop_ = on;
    for (int i = 0; i < kJoints; ++i) {
      v_cmd_[i] = 0.0;
      t_cmd_[i] = -std::numeric_limits<double>::infinity();
    }
  }

  // The world's load on axis i's carriage [N] along the axis's positive direction (the guide wire's axial load:
  // sim/joint_loads, ctr_sim.world WorldState.feed_load), held until set again.  It reaches the motor, and so its
  // drive force u, through the closed side of the backlash play only (the carriage pressed against the motor's
  // face); inside the open play the carriage stays where it is.  False (refused) for a non-finite value or a
  // magnitude beyond the axis's force_limit.
  bool set_load(int i, double f) {
    if (i < 0 || i >= kJoints || !std::isfinite(f) || std::fabs(f) > a_[i].force_limit) return false;
    load_[i] = f;
    return true;
  }
  const Arr& load() const { return load_; }

  // Advance by n whole control periods.
  void step(int n) {
    for (int k = 0; k < n; ++k) tick(kPeriod);
  }

  bool estop() const { return estop_; }
  double time() const { return time_; }
  double command_timeout() const { return command_timeout_; }
  const Arr& x_m() const { return x_m_; }
  const Arr& v_m() const { return v_m_; }
  const Arr& force() const { return force_; }
  const Arr& x_c() const { return x_c_; }
  const Arr& x_sp() const { return x_sp_; }
  const Arr& v_sp() const { return v_sp_; }
  const Arr& t_cmd() const { return t_cmd_; }
  const std::array<uint64_t, kJoints>& limit_hits() const { return hits_; }
  const Counts& counts() const { return counts_; }
  const AxisParams& axis(int i) const { return a_[i]; }
  const std::vector<std::string>& names() const { return names_; }

 private:
  void tick(double h) {
    const bool timed_out_all = estop_;
    for (int i = 0; i < kJoints; ++i) {
      const AxisParams& p = a_[i];
      // 1. PID on the encoder, zero-order hold, conditional anti-windup
      double e = x_sp_[i] - x_m_[i];
      double u_raw = p.kp * e + p.ki * integ_[i] + p.kd * (v_sp_[i] - v_m_[i]);
      double u = std::min(std::max(u_raw, -p.force_limit), p.force_limit);
      bool winding = u != u_raw && ((e > 0) == (u_raw > 0)) && e != 0.0;
      if (!winding) integ_[i] += e * h;
      // 2. exact integration of m v' = u + f - b v over h with u held; f the load, when the play is closed on
      // the side it pushes the carriage to (the carriage at the motor's face, within rounding)
      double half0 = 0.5 * p.backlash;
      double f = 0.0;
      if (load_[i] < 0.0 && x_c_[i] <= x_m_[i] - half0 + kContactTolerance) f = load_[i];
      if (load_[i] > 0.0 && x_c_[i] >= x_m_[i] + half0 - kContactTolerance) f = load_[i];
      double x1, v1;
      if (p.damping == 0.0) {
        double acc = (u + f) / p.mass;
        x1 = x_m_[i] + v_m_[i] * h + 0.5 * acc * h * h;
        v1 = v_m_[i] + acc * h;
      } else {
        double tau = p.mass / p.damping;
        double decay = std::exp(-h / tau);
        double v_inf = (u + f) / p.damping;
        v1 = v_inf + (v_m_[i] - v_inf) * decay;
        x1 = x_m_[i] + v_inf * h + (v_m_[i] - v_inf) * tau * (1.0 - decay);
      }
      // 3. backlash dead band between motor and carriage
      double half = 0.5 * p.backlash;
      x_c_[i] = std::min(std::max(x_c_[i], x1 - half), x1 + half);
      // 4. setpoint for the next period: target velocity, acceleration limit, braking distance to the limits
      // (trapezoidal integration: from v in steps of a_max h the stopping distance is exactly v^2 / (2 a_max))
      double target = (timed_out_all || (time_ - t_cmd_[i]) > command_timeout_) ? 0.0 : v_cmd_[i];
      double dv_max = p.max_acceleration * h;
      double v = v_sp_[i] + std::min(std::max(target - v_sp_[i], -dv_max), dv_max);
      double ah2 = 0.5 * p.max_acceleration * h;
      double room_up = std::max(p.max - x_sp_[i] - 0.5 * v_sp_[i] * h, 0.0);
      double room_dn = std::max(x_sp_[i] - p.min + 0.5 * v_sp_[i] * h, 0.0);
      double v_up = -ah2 + std::sqrt(ah2 * ah2 + 2.0 * p.max_acceleration * room_up);
      double v_dn = ah2 - std::sqrt(ah2 * ah2 + 2.0 * p.max_acceleration * room_dn);
      v = std::min(std::max(v, std::min(v_dn, 0.0)), std::max(v_up, 0.0));
      double x = x_sp_[i] + 0.5 * (v_sp_[i] + v) * h;
      bool at_limit = x >= p.max - kLimitTolerance || x <= p.min + kLimitTolerance;
      if (x >= p.max - kLimitTolerance)
        x = p.max;
      else if (x <= p.min + kLimitTolerance)
        x = p.min;
      if (at_limit) {
        v = 0.0;
        if (!at_limit_[i]) hits_[i] += 1;
      }
      at_limit_[i] = at_limit;
      x_sp_[i] = x;
      v_sp_[i] = v;
      x_m_[i] = x1;
      v_m_[i] = v1;
      force_[i] = u;
    }
    time_ += h;
  }

  std::vector<std::string> names_;
  std::array<AxisParams, kJoints> a_{};
  double command_timeout_;
  double time_ = 0.0;
  Arr x_sp_{}, v_sp_{}, x_m_{}, v_m_{}, x_c_{}, integ_{}, force_{}, v_cmd_{}, t_cmd_{}, load_{};
  std::array<bool, kJoints> at_limit_{};
  std::array<uint64_t, kJoints> hits_{};
  bool estop_ = false;
  Counts counts_;
};

// What Python reads of the running model (copied by the tick when the slot is free).
struct DriverSnapshot {
  double time = 0.0;
  ctr_rt::JointSample measured;
  Arr carriage{}, t_cmd{}, setpoint{}, setpoint_velocity{};
  std::array<uint64_t, kJoints> limit_hits{};
  Counts counts;
  bool estop = false;
  double last_command_s = -std::numeric_limits<double>::infinity();  // node clock [s] of the newest accepted
};

struct ServoCommand {
  Arr velocity{};
  double stamp = 0.0;
};

// sim/joint_loads: the world's load on the named axes [N] (the others keep theirs)
struct LoadsIn {
  Arr load{};
  std::array<bool, kJoints> set{};
};

// The driver node's real-time part: owns the running model (ctr_sim.driver_node documents the node).
class DriverRt {
 public:
  DriverRt(DriverModel model, double max_command_age, double max_future, int true_every, int throttled_every,
           int max_catchup)
      : model_(std::move(model)),
        max_age_(max_command_age),
        max_future_(max_future),
        true_every_(true_every),
        throttled_every_(throttled_every),
        max_catchup_(max_catchup) {
    std_msgs__msg__Bool__init(&estop_msg_);
    sensor_msgs__msg__JointState__init(&servo_msg_);
    sensor_msgs__msg__JointState__init(&loads_msg_);
  }
  ~DriverRt() {
    stop();
    std_msgs__msg__Bool__fini(&estop_msg_);
    sensor_msgs__msg__JointState__fini(&servo_msg_);
    sensor_msgs__msg__JointState__fini(&loads_msg_);
  }

  void start(uintptr_t context, uintptr_t clock, uintptr_t servo_sub, uintptr_t estop_sub, uintptr_t pub_measured,
             uintptr_t pub_true, uintptr_t pub_throttled, int priority, int io_priority,
             const std::map<std::string, std::pair<std::string, std::string>>& taps = {}, uintptr_t loads_sub = 0) {
    clock_.set(clock);
    const auto& names = model_.names();
    ch_measured_ = pub_.add("measured_js", pub_measured, names, true, true, true);
    ch_true_ = pub_.add("sim/true_js", pub_true, names, true, false, false);
    ch_throttled_ = pub_throttled ? pub_.add("measured_js/throttled", pub_throttled, names, true, true, true) : -1;
    pub_.enable_taps(taps, ctr_rt::kTapSlots, ctr_rt::kTapSlotSize);
    taker_.add(servo_sub, [this](rcl_subscription_t* s) { take_servo(s); });
    taker_.add(estop_sub, [this](rcl_subscription_t* s) { take_estop(s); });
    if (loads_sub) taker_.add(loads_sub, [this](rcl_subscription_t* s) { take_loads(s); });
    pub_.start(io_priority, "drv-publish");
    taker_.start(context, io_priority, "drv-take");
    loop_.start(kPeriod, priority, max_catchup_, [this](int n, double t) { tick(n, t); }, 0.005, &clock_,
                "drv-tick");
  }

  void stop() {
    loop_.stop();
    taker_.stop();
    pub_.stop();
  }

  DriverSnapshot snapshot() { return snap_.read(); }
  ctr_rt::RtLoop& loop() { return loop_; }
  ctr_rt::DropCounts& drops() { return drops_; }
  ctr_rt::JointStatePublisher& publisher() { return pub_; }

 private:
  // the inputs' stamp rule (ctr_sim.driver_node): '' or the drop cause, with its detail
  const char* stamp_cause(const std_msgs__msg__Header& h, double now, std::string& detail) const {
    return ctr_rt::check_stamp(ctr_rt::stamp_seconds(h.stamp), now, max_age_, max_future_, detail);
  }

  void take_servo(rcl_subscription_t* sub) {
    ctr_rt::take_all(sub, servo_msg_, [this](sensor_msgs__msg__JointState& m) {
      double now = clock_.now();
      std::string detail;
      const char* cause = stamp_cause(m.header, now, detail);
      ServoCommand cmd;
      if (!*cause) cause = parse(m, cmd, detail);
      if (*cause) {
        drops_.drop("servo_jv", cause, detail);
        return;
      }
      cmd.stamp = now;
      servo_.write(cmd);
    });
  }

  // servo_jv's rules (ctr_sim.driver_node "Command semantics"): a subset of the joints, the others zero.
  const char* parse(const sensor_msgs__msg__JointState& m, ServoCommand& cmd, std::string& detail) {
    size_t n = m.name.size;
    if (n == 0) {
      detail = "servo_jv names no joint";
      return "missing_joint";
    }
    std::array<bool, kJoints> seen{};
    std::vector<std::string> unknown;
    std::vector<int> index(n);
    for (size_t k = 0; k < n; ++k) {
      index[k] = model_.index(ctr_rt::c_str(m.name.data[k]));
      if (index[k] < 0) unknown.push_back(ctr_rt::c_str(m.name.data[k]));
    }
    if (!unknown.empty()) {
      detail = "unknown joint name(s) [";
      for (size_t k = 0; k < unknown.size(); ++k) detail += (k ? ", '" : "'") + unknown[k] + "'";
      detail += "]";
      return "unknown_joint";
    }
    for (size_t k = 0; k < n; ++k) {
      if (seen[index[k]]) {
        detail = "duplicate joint names";
        return "bad_names";
      }
      seen[index[k]] = true;
    }
    if (m.velocity.size != n) {
      detail = std::to_string(n) + " names but " + std::to_string(m.velocity.size) + " velocity values";
      return "bad_size";
    }
    cmd.velocity.fill(0.0);
    for (size_t k = 0; k < n; ++k) {
      double v = m.velocity.data[k];
      if (!std::isfinite(v)) {
        detail = "velocity of '" + ctr_rt::c_str(m.name.data[k]) + "' is not finite";
        return "non_finite";
      }
      cmd.velocity[index[k]] = v;
    }
    return "";
  }

  // sim/joint_loads (ctr_sim.driver_node): names and efforts [N] of the same length, known joints, each finite and
  // within the axis's force_limit; stamped no older than max_command_age
  void take_loads(rcl_subscription_t* sub) {
    ctr_rt::take_all(sub, loads_msg_, [this](sensor_msgs__msg__JointState& m) {
      std::string detail;
      const char* cause = stamp_cause(m.header, clock_.now(), detail);
      LoadsIn in;
      size_t n = m.name.size;
      if (!*cause && m.effort.size != n) {
        detail = std::to_string(n) + " names but " + std::to_string(m.effort.size) + " effort values";
        cause = "bad_size";
      }
      for (size_t k = 0; !*cause && k < n; ++k) {
        int i = model_.index(ctr_rt::c_str(m.name.data[k]));
        double f = m.effort.data[k];
        if (i < 0) {
          detail = std::string("unknown joint '") + ctr_rt::c_str(m.name.data[k]) + "'";
          cause = "unknown_joint";
        } else if (!std::isfinite(f)) {
          detail = "load on '" + model_.names()[i] + "' is not finite";
          cause = "non_finite";
        } else if (std::fabs(f) > model_.axis(i).force_limit) {
          detail = "load on '" + model_.names()[i] + "' beyond the axis's force limit";
          cause = "out_of_range";
        } else {
          in.load[i] = f;
          in.set[i] = true;
        }
      }
      if (*cause) {
        drops_.drop("sim/joint_loads", cause, detail);
        return;
      }
      loads_.write(in);
      drops_.ok("sim/joint_loads");
    });
  }

  void take_estop(rcl_subscription_t* sub) {
    ctr_rt::take_all(sub, estop_msg_, [this](std_msgs__msg__Bool& m) {
      estop_req_.store(m.data ? 1 : 0);
      drops_.ok("estop");
    });
  }

  void tick(int n, double now) {
    int e = estop_req_.load();
    if (e >= 0 && (e == 1) != model_.estop()) {
      model_.set_estop(e == 1);
    }
    LoadsIn loads;
    if (loads_.try_read(loads, loads_seen_))
      for (int i = 0; i < kJoints; ++i)
        if (loads.set[i]) model_.set_load(i, loads.load[i]);
    ServoCommand cmd;
    if (servo_.try_read(cmd, servo_seen_)) {
      static const int idx[kJoints] = {0, 1, 2, 3, 4, 5};
      if (model_.command_indexed(idx, cmd.velocity.data(), kJoints, model_.time())) {
        accepted_.fetch_add(1, std::memory_order_relaxed);
        last_command_s_ = now;
      }
    }
    model_.step(n);
    ticks_ += static_cast<uint64_t>(n);
    ctr_rt::JointSample s;
    s.stamp = now;
    s.position = model_.x_m();
    s.velocity = model_.v_m();
    s.effort = model_.force();
    pub_.offer(ch_measured_, s);
    if (ch_throttled_ >= 0 && static_cast<int>(ticks_ % throttled_every_) < n) pub_.offer(ch_throttled_, s);
    if (static_cast<int>(ticks_ % true_every_) < n) {
      ctr_rt::JointSample t;
      t.stamp = now;
      t.position = model_.x_c();
      pub_.offer(ch_true_, t);
    }
    DriverSnapshot snap;
    snap.time = model_.time();
    snap.measured = s;
    snap.carriage = model_.x_c();
    snap.t_cmd = model_.t_cmd();
    snap.setpoint = model_.x_sp();
    snap.setpoint_velocity = model_.v_sp();
    snap.limit_hits = model_.limit_hits();
    snap.counts = model_.counts();
    snap.estop = model_.estop();
    snap.last_command_s = last_command_s_;
    snap_.try_write(snap);  // Python holds it: the next tick's snapshot
  }

 public:
  uint64_t accepted() const { return accepted_.load(); }

 private:
  DriverModel model_;
  ctr_rt::NodeClock clock_;
  double max_age_, max_future_;
  int true_every_, throttled_every_, max_catchup_;
  ctr_rt::RtLoop loop_;
  ctr_rt::Taker taker_;
  ctr_rt::JointStatePublisher pub_;
  ctr_rt::DropCounts drops_;
  ctr_rt::Slot<ServoCommand> servo_;
  ctr_rt::Slot<LoadsIn> loads_;
  ctr_rt::Slot<DriverSnapshot> snap_;
  uint64_t servo_seen_ = 0, loads_seen_ = 0, ticks_ = 0;
  std::atomic<uint64_t> accepted_{0};
  double last_command_s_ = -std::numeric_limits<double>::infinity();
  std::atomic<int> estop_req_{-1};
  int ch_measured_ = -1, ch_true_ = -1, ch_throttled_ = -1;
  std_msgs__msg__Bool estop_msg_{};
  sensor_msgs__msg__JointState servo_msg_{};
  sensor_msgs__msg__JointState loads_msg_{};
};

py::list arr_list(const Arr& a) {
  py::list l;
  for (double x : a) l.append(x);
  return l;
}

py::dict counts_dict(const Counts& c) {
  py::dict d;
  d["rejected_nonfinite"] = c.rejected_nonfinite;
  d["rejected_unknown_joint"] = c.rejected_unknown_joint;
  d["rejected_malformed"] = c.rejected_malformed;
  d["ignored_during_estop"] = c.ignored_during_estop;
  d["velocity_clamped"] = c.velocity_clamped;
  return d;
}

}  // namespace

// Bindings shared with ctr_control's core: loop statistics and drop counts of a real-time node.
#include "ctr_common/rt_bindings.hpp"

PYBIND11_MODULE(_driver_core, m) {
  m.doc() = "The simulated driver's compiled 1 kHz tick (ctr_sim.axes documents the model).";
  m.attr("CONTROL_PERIOD") = kPeriod;
  m.attr("LIMIT_TOLERANCE") = kLimitTolerance;
  py::class_<AxisParams>(m, "AxisParams")
      .def(py::init<>())
      .def_readwrite("min", &AxisParams::min)
      .def_readwrite("max", &AxisParams::max)
      .def_readwrite("max_velocity", &AxisParams::max_velocity)
      .def_readwrite("max_acceleration", &AxisParams::max_acceleration)
      .def_readwrite("mass", &AxisParams::mass)
      .def_readwrite("damping", &AxisParams::damping)
      .def_readwrite("force_limit", &AxisParams::force_limit)
      .def_readwrite("kp", &AxisParams::kp)
      .def_readwrite("ki", &AxisParams::ki)
      .def_readwrite("kd", &AxisParams::kd)
      .def_readwrite("backlash", &AxisParams::backlash);

  py::class_<DriverModel>(m, "DriverModel")
      .def(py::init<const std::vector<std::string>&, const std::vector<AxisParams>&, double,
                    const std::vector<double>&>(),
           py::arg("names"), py::arg("axes"), py::arg("command_timeout"), py::arg("initial_positions"))
      .def("command", &DriverModel::command, py::arg("names"), py::arg("velocities"),
           py::arg("arrival_time") = py::none())
      .def("set_estop", &DriverModel::set_estop)
      .def("set_load", &DriverModel::set_load, py::arg("axis"), py::arg("load"))
      .def_property_readonly("load", [](const DriverModel& d) { return arr_list(d.load()); })
      .def("step", &DriverModel::step, py::arg("periods"))
      .def_property_readonly("time", &DriverModel::time)
      .def_property_readonly("estop", &DriverModel::estop)
      .def_property_readonly("position", [](const DriverModel& d) { return arr_list(d.x_m()); })
      .def_property_readonly("velocity", [](const DriverModel& d) { return arr_list(d.v_m()); })
      .def_property_readonly("force", [](const DriverModel& d) { return arr_list(d.force()); })
      .def_property_readonly("carriage", [](const DriverModel& d) { return arr_list(d.x_c()); })
      .def_property_readonly("setpoint", [](const DriverModel& d) { return arr_list(d.x_sp()); })
      .def_property_readonly("setpoint_velocity", [](const DriverModel& d) { return arr_list(d.v_sp()); })
      .def_property_readonly("command_times", [](const DriverModel& d) { return arr_list(d.t_cmd()); })
      .def_property_readonly("limit_hits",
                             [](const DriverModel& d) {
                               std::vector<uint64_t> v(d.limit_hits().begin(), d.limit_hits().end());
                               return v;
                             })
      .def_property_readonly("counts", [](const DriverModel& d) { return counts_dict(d.counts()); });

  py::class_<DriverRt>(m, "DriverRt")
      .def(py::init<DriverModel, double, double, int, int, int>(), py::arg("model"), py::arg("max_command_age"),
           py::arg("max_future"), py::arg("true_every"), py::arg("throttled_every"), py::arg("max_catchup"))
      .def("start", &DriverRt::start, py::arg("context"), py::arg("clock"), py::arg("servo_sub"), py::arg("estop_sub"),
           py::arg("pub_measured"), py::arg("pub_true"), py::arg("pub_throttled"), py::arg("priority"),
           py::arg("io_priority"), py::arg("taps") = std::map<std::string, std::pair<std::string, std::string>>{},
           py::arg("loads_sub") = 0, py::call_guard<py::gil_scoped_release>())
      .def("stop", &DriverRt::stop, py::call_guard<py::gil_scoped_release>())
      .def("snapshot",
           [](DriverRt& d) {
             DriverSnapshot s = d.snapshot();
             py::dict out;
             out["time"] = s.time;
             out["position"] = arr_list(s.measured.position);
             out["velocity"] = arr_list(s.measured.velocity);
             out["effort"] = arr_list(s.measured.effort);
             out["carriage"] = arr_list(s.carriage);
             out["command_times"] = arr_list(s.t_cmd);
             out["setpoint"] = arr_list(s.setpoint);
             out["setpoint_velocity"] = arr_list(s.setpoint_velocity);
             out["limit_hits"] = std::vector<uint64_t>(s.limit_hits.begin(), s.limit_hits.end());
             out["counts"] = counts_dict(s.counts);
             out["estop"] = s.estop;
             out["last_command_s"] = s.last_command_s;
             return out;
           })
      .def("loop_stats", [](DriverRt& d, double w) { return ctr_rt_py::loop_stats(d.loop(), w); },
           py::arg("window_s") = 1.0)
      .def("drop_counts", [](DriverRt& d) { return ctr_rt_py::drop_counts(d.drops()); })
      .def("publisher_stats", [](DriverRt& d) { return ctr_rt_py::publisher_stats(d.publisher()); })
      .def_property_readonly("accepted", &DriverRt::accepted);

  ctr_rt_py::bind_reference_loop(m);
}
