// ctr_control._core: the controller's 1 kHz tick in C++ (the one implementation of every per-tick rule).
//
// What is here, each documented in the Python module that binds it (units SI, joint order ctr_control.laws):
//   laws.py       SampleHistory, TipEstimator (the complementary filter), TipCorrector (vision correction),
//                 ContactDetector, the per-tick mode I / mode II laws (seed 000 eqs. 24-27, 28) on the
//                 pre-inverted law matrices the slow side prepared, auto-orient (eq. 25);
//   backlash.py   BacklashModel (play operator and take-up planner);
//   supervisor.py Supervisor (limits, saturations, force hold, stale inputs) and force_upper_bound;
//   modes.py      ModeMachine (guarded transitions);
//   core.py       Core: one tick (ControllerCore.step), the model hand-over, mode requests;
//   controller_node.py  ControllerRt: the Core at 1 kHz on a SCHED_FIFO thread of the node's process, its inputs
//                 (measured_js, operator/command, estop, force/estimate, measured_cf) taken by a taker thread,
//                 servo_jv published by a publisher thread (ctr_common/rt.hpp); observations, models and mode
//                 requests handed over from Python through try-lock slots.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <ctr_msgs/msg/operator_command.h>
#include <ctr_msgs/msg/tip_force.h>
#include <geometry_msgs/msg/wrench_stamped.h>
#include <std_msgs/msg/bool.h>

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "ctr_common/rt.hpp"

namespace py = pybind11;

namespace {

constexpr int N = 6;
constexpr int ANGLE_TUBE = 3, STENT_PUSHER = 4, GUIDE_WIRE = 5;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr int IDLE = 0, ORIENT = 1, ADVANCE = 2, FAULT = 3;
const char* const kModeNames[4] = {"IDLE", "ORIENT", "ADVANCE", "FAULT"};
using V3 = std::array<double, 3>;
using V4 = std::array<double, 4>;
using V6 = std::array<double, N>;
const V3 kNaN3 = {NAN, NAN, NAN};

// Python's repr of a float (shortest round trip), for messages that quote a parameter as Python did.
std::string repr(double x) {
  if (std::isinf(x)) return x > 0 ? "inf" : "-inf";
  if (std::isnan(x)) return "nan";
  char buf[64];
  auto r = std::to_chars(buf, buf + sizeof buf, x);
  std::string s(buf, r.ptr);
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  auto e = s.find('e');
  if (e != std::string::npos) {  // Python writes 1e-05, C++ 1e-05 too; but 1e+20 vs 1e+20: same
    std::string mant = s.substr(0, e), ex = s.substr(e + 1);
    char sign = '+';
    if (!ex.empty() && (ex[0] == '-' || ex[0] == '+')) {
      sign = ex[0];
      ex = ex.substr(1);
    }
    if (ex.size() < 2) ex = "0" + ex;
    if (mant.size() > 2 && mant.compare(mant.size() - 2, 2, ".0") == 0) mant = mant.substr(0, mant.size() - 2);
    s = mant + "e" + sign + ex;
  }
  return s;
}

std::string fmt(const char* f, double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, x);
  return buf;
}

// Python's "%.3g"-style for the messages (C's %g differs from Python's only in corner cases we do not hit)
std::string g3(double x) { return fmt("%.3g", x); }

double wrap_angle(double a) {
  // Python: (a + pi) % (2 pi) - pi, with the sign of the divisor
  double m = std::fmod(a + M_PI, 2.0 * M_PI);
  if (m < 0) m += 2.0 * M_PI;
  return m - M_PI;
}

bool all_finite(const double* v, size_t n) {
  double s = 0.0;
  for (size_t i = 0; i < n; ++i) s += v[i];
  return std::isfinite(s);
}
template <size_t K>
bool all_finite(const std::array<double, K>& v) {
  return all_finite(v.data(), K);
}

// ---------------------------------------------------------------------------------------------- laws.py
struct CorrectionGains {
  double kp = 4.0, ki = 2.0, integral_limit = 0.2e-3, max_speed = 0.5e-3;
};

class TipCorrector {
 public:
  explicit TipCorrector(CorrectionGains g = {}) : gains(g) {}
  void reset() { I_ = {0, 0, 0}; }
  V3 integral() const { return I_; }
  V3 orient(const V3& est, const V3& ref, double dt) {
    return output({ref[0] - est[0], ref[1] - est[1], ref[2] - est[2]}, dt);
  }
  V3 advance(const V3& est, const V3& line, const V3& u, double dt) {
    V3 e = {line[0] - est[0], line[1] - est[1], line[2] - est[2]};
    double d = e[0] * u[0] + e[1] * u[1] + e[2] * u[2];
    for (int k = 0; k < 3; ++k) e[k] -= d * u[k];
    d = I_[0] * u[0] + I_[1] * u[1] + I_[2] * u[2];
    for (int k = 0; k < 3; ++k) I_[k] -= d * u[k];
    V3 v = output(e, dt);
    d = v[0] * u[0] + v[1] * u[1] + v[2] * u[2];
    for (int k = 0; k < 3; ++k) v[k] -= d * u[k];
    return v;
  }
  CorrectionGains gains;

 private:
  V3 output(const V3& e, double dt) {
    const CorrectionGains& g = gains;
    if (g.ki > 0 && dt > 0) {
      for (int k = 0; k < 3; ++k) I_[k] = std::min(std::max(I_[k] + e[k] * dt, -g.integral_limit), g.integral_limit);
    }
    V3 v = {g.kp * e[0] + g.ki * I_[0], g.kp * e[1] + g.ki * I_[1], g.kp * e[2] + g.ki * I_[2]};
    double speed = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (speed > g.max_speed) {
      double s = g.max_speed / speed;
      for (auto& x : v) x *= s;
    }
    return v;
  }
  V3 I_ = {0, 0, 0};
};

class SampleHistory {
 public:
  SampleHistory(int capacity, int dim) : n_(std::max(2, capacity)), dim_(dim), t_(n_), p_(n_) { clear(); }
  void clear() {
    std::fill(t_.begin(), t_.end(), -kInf);
    i_ = -1;
  }
  void append(double t, const V4& s) {
    int i = (i_ + 1) % n_;
    t_[i] = t;
    p_[i] = s;
    i_ = i;
  }
  std::optional<V4> latest() const {
    if (i_ < 0) return std::nullopt;
    return p_[i_];
  }
  std::optional<V4> at(double stamp) const {
    if (i_ < 0) return std::nullopt;
    if (stamp > t_[i_] + 1e-9) return std::nullopt;
    if (stamp >= t_[i_]) return p_[i_];
    for (int k = 1; k < n_; ++k) {
      int j = ((i_ - k) % n_ + n_) % n_;
      if (!std::isfinite(t_[j])) return std::nullopt;
      if (t_[j] <= stamp) {
        int j1 = (j + 1) % n_;
        double w = t_[j1] > t_[j] ? (stamp - t_[j]) / (t_[j1] - t_[j]) : 1.0;
        V4 out{};
        for (int d = 0; d < dim_; ++d) out[d] = (1.0 - w) * p_[j][d] + w * p_[j1][d];
        return out;
      }
    }
    return std::nullopt;
  }
  int dim() const { return dim_; }

 private:
  int n_, dim_;
  std::vector<double> t_;
  std::vector<V4> p_;
  int i_ = -1;
};

class TipEstimator {
 public:
  TipEstimator(double gain, double history, double period, int dim)
      : gain(gain), dim_(dim), hist_(static_cast<int>(std::ceil(history / period)) + 1, dim) {}
  void reset() {
    hist_.clear();
    offset = {0, 0, 0, 0};
  }
  V4 predict(double t, const V4& p) {
    hist_.append(t, p);
    prediction = p;
    return estimate();
  }
  bool observe(double stamp, const V4& y, const std::array<bool, 4>* mask = nullptr) {
    auto p = hist_.at(stamp);
    if (!p) return false;
    V4 innov{};
    for (int d = 0; d < dim_; ++d) innov[d] = y[d] - (*p)[d] - offset[d];
    if (dim_ == 4) innov[3] = wrap_angle(innov[3]);
    if (mask)
      for (int d = 0; d < dim_; ++d)
        if (!(*mask)[d]) innov[d] = 0.0;
    for (int d = 0; d < dim_; ++d) offset[d] += gain * innov[d];
    return true;
  }
  V4 estimate() const {
    V4 e{};
    for (int d = 0; d < dim_; ++d) e[d] = prediction[d] + offset[d];
    return e;
  }
  int dim() const { return dim_; }
  double gain;
  V4 offset = {0, 0, 0, 0};
  V4 prediction = {0, 0, 0, 0};

 private:
  int dim_;
  SampleHistory hist_;
};

struct FreeOrientGains {
  double force_on = 3e-3, force_off = 1.5e-3, hold = 0.5, estimator_gain = 0.8;
  CorrectionGains correction{10.0, 20.0, 0.2e-3, 0.5e-3};
};

class ContactDetector {
 public:
  explicit ContactDetector(FreeOrientGains s) : s_(s) {}
  bool update(double t, double b) {
    if (!std::isfinite(b)) return in_contact;
    if (b >= s_.force_on) {
      in_contact = true;
      t_low_ = kInf;
    } else if (b < s_.force_off) {
      if (t_low_ > t) t_low_ = t;
      if (in_contact && t - t_low_ >= s_.hold) in_contact = false;
    } else {
      t_low_ = kInf;
    }
    return in_contact;
  }
  bool in_contact = false;

 private:
  FreeOrientGains s_;
  double t_low_ = -kInf;
};

// laws.ContactRelief: the force-guided contact law's settings (laws.py documents them; validated there).
struct ReliefParams {
  double stiffness = 60.0;      // [N/m] the wire's lateral load at the hole per metre of stage offset
  double time_constant = 0.3;   // [s] of the first-order relief
  double max_speed = 0.3e-3;    // [m/s] stage speed cap
  double max_age = 0.3;         // [s] an estimate older than this moves nothing
  double band = 0.2e-3;         // [N] dead band beyond z sigma
};

// laws.contact_relief: the stage velocity [m/s] (frame O; z = 0) that relieves the load `force` [N] the tissue
// puts on the wire at the hole (frame O x, y; covariance `cov` 2x2 row-major [N^2]), the wire through the hole
// along `axis_angle` [rad from x_O].  f = F.n with n = (-sin a, cos a), sigma^2 = n^T S n, b = band;
// v = sign(f) (|f| - z sigma - b) / (k tau) n for |f| > z sigma + b, capped at max_speed, else 0 (and 0 for
// any non-finite input).  The straight wire from A along theta_L1 through H carries no load; a load pushes the wire
// towards that line, so moving A along the load's lateral part relieves it at the lateral stiffness k.
V3 contact_relief(const V3& force, const V4& cov, double axis_angle, double z, const ReliefParams& p) {
  const double nx = -std::sin(axis_angle), ny = std::cos(axis_angle);
  const double f = force[0] * nx + force[1] * ny;
  const double var = nx * (cov[0] * nx + cov[1] * ny) + ny * (cov[2] * nx + cov[3] * ny);
  const double excess = std::fabs(f) - z * std::sqrt(std::max(var, 0.0)) - p.band;
  if (!(excess > 0.0) || !std::isfinite(excess)) return {0.0, 0.0, 0.0};
  const double speed = std::copysign(std::min(excess / (p.stiffness * p.time_constant), p.max_speed), f);
  return {speed * nx, speed * ny, 0.0};
}

// (rate [rad/s], done) of laws.auto_orient_rate; the caller has validated the gains
std::pair<double, bool> auto_orient_rate(double tip_angle, double target, double max_rate, double gain, double tol) {
  double err = wrap_angle(target - tip_angle);
  if (std::fabs(err) <= tol) return {0.0, true};
  return {std::min(std::max(gain * err, -max_rate), max_rate), false};
}

double target_angle(const V3& u) { return std::atan2(u[1], u[0]); }

// seed 000 eq. 28: the 3x3 compensation on the stage part of the joint rates (laws.apply_compensation)
V6 compensate(V6 q, const std::array<V3, 3>& c) {
  V3 s = {q[0], q[1], q[2]};
  for (int k = 0; k < 3; ++k) q[k] = c[k][0] * s[0] + c[k][1] * s[1] + c[k][2] * s[2];
  return q;
}

// ---------------------------------------------------------------------------------------------- backlash.py
struct BacklashParams {
  V3 widths = {0.2e-3, 0.2e-3, 0.2e-3};
  double takeup_speed = 1.0e-3, takeup_acceleration = 10.0e-3, reverse_speed = 20.0e-6, tolerance = 0.2e-6;
};

class BacklashModel {
 public:
  explicit BacklashModel(BacklashParams p = {}) : p(p) {
    for (int i = 0; i < 3; ++i) half[i] = 0.5 * p.widths[i];
  }
  bool enabled() const { return half[0] > 0 || half[1] > 0 || half[2] > 0; }
  void reset(const V3& m, const std::array<int, 3>& engaged = {0, 0, 0}) {
    motor = m;
    for (int i = 0; i < 3; ++i) carriage[i] = m[i] - engaged[i] * half[i];
    has = true;
    speed_ = {0, 0, 0};
    active = {0, 0, 0};
  }
  V3 update(const V3& m) {
    if (!has) {
      reset(m);
      return carriage;
    }
    for (int i = 0; i < 3; ++i) {
      if (carriage[i] < m[i] - half[i])
        carriage[i] = m[i] - half[i];
      else if (carriage[i] > m[i] + half[i])
        carriage[i] = m[i] + half[i];
    }
    motor = m;
    return carriage;
  }
  double remaining(int i, int d) const { return std::max(0.0, half[i] - d * (motor[i] - carriage[i])); }
  std::pair<V3, bool> plan(const V3& v, double dt) {
    V3 out = v;
    if (!has) return {out, false};
    std::array<int, 3> want = {0, 0, 0};
    for (int i = 0; i < 3; ++i) {
      double vi = out[i];
      if (half[i] <= 0.0 || vi == 0.0) continue;
      int d = vi > 0 ? 1 : -1;
      if (remaining(i, d) <= p.tolerance) continue;
      if (std::fabs(vi) >= p.reverse_speed || active[i] == d)
        want[i] = d;
      else
        out[i] = 0.0;
    }
    if (!want[0] && !want[1] && !want[2]) {
      active = {0, 0, 0};
      speed_ = {0, 0, 0};
      return {out, false};
    }
    V3 cmd = {0, 0, 0};
    for (int i = 0; i < 3; ++i) {
      int d = want[i];
      if (d == 0) {
        speed_[i] = 0.0;
        continue;
      }
      if (active[i] != d) speed_[i] = 0.0;
      double rem = std::max(remaining(i, d) - p.tolerance * 0.5, 0.0);
      double acc = p.takeup_acceleration;
      double h = 0.5 * acc * dt;
      double brake = -h + std::sqrt(h * h + 2.0 * acc * rem);
      double s = std::min({speed_[i] + acc * dt, p.takeup_speed, brake, rem / dt});
      speed_[i] = s;
      cmd[i] = d * s;
    }
    active = want;
    return {cmd, true};
  }
  BacklashParams p;
  V3 half{}, carriage{}, motor{};
  bool has = false;
  std::array<int, 3> active = {0, 0, 0};

 private:
  V3 speed_ = {0, 0, 0};
};

// ---------------------------------------------------------------------------------------------- supervisor.py
struct JointLimits {
  V6 q_min{}, q_max{}, v_max{}, a_max{};
};

struct SupervisorParams {
  double command_timeout = 0.100, observation_timeout_advance = 0.300, joint_state_timeout = 0.020,
         force_limit = 0.015, idle_force_limit = 0.050, force_z = 1.645, force_release = 0.8,
         force_sensing_timeout = 0.75, min_singular_value = 1e-3, max_condition = 1e4;
  V3 workspace_min = {-kInf, -kInf, -kInf}, workspace_max = {kInf, kInf, kInf};
};

// supervisor.force_upper_bound: |F| + z sqrt(u^T S u), u = F/|F| (x, y); largest eigenvalue of S at F = 0
double force_upper_bound(double fx, double fy, const V4& S, double z) {
  double mag = std::hypot(fx, fy);
  double var;
  if (mag > 0) {
    double ux = fx / mag, uy = fy / mag;
    var = ux * (S[0] * ux + S[1] * uy) + uy * (S[2] * ux + S[3] * uy);
  } else {
    double a = S[0], d = S[3], b = 0.5 * (S[1] + S[2]);
    var = 0.5 * (a + d) + std::sqrt(0.25 * (a - d) * (a - d) + b * b);
  }
  return mag + z * std::sqrt(std::max(var, 0.0));
}

// supervisor.FeedForceModel: the guide wire's axial load from its actuator's drive force (not in the seeds).  The
// actuator's plant m dv/dt = u + f - b v with the drive force u held over the interval h between two measured_js
// samples gives v1 = v_inf + (v0 - v_inf) d, d = exp(-b h / m), v_inf = (u + f) / b, hence
// f = b (v1 - d v0) / (1 - d) - u (b = 0: f = m (v1 - v0) / h - u).  f [N] is along the feed (negative resists it).
// The rate of |f| over the last rate_window [s] gives the load the feed still adds while it stops (stop_margin).
// [N] the hold's bound of an axial-load estimate f [N] of standard deviation sd [N] at rest: |f| + z sd
inline double feed_rest_bound(double f, double sd, double z) { return std::fabs(f) + z * sd; }

struct FeedForceParams {
  double mass = 0.1, damping = 5.0, std = 0.5e-3, max_gap = 1.5e-3;  // [kg, N s/m, N, s]
  double latency = 0.03, rate_window = 0.02;                           // [s, s]
};

class FeedForceObserver {
 public:
  explicit FeedForceObserver(FeedForceParams p = {}) : p(p) {}
  void reset() {
    has_prev_ = false;
    valid = false;
    load = NAN;
    stamp = -kInf;
    rate = 0.0;
    n_hist_ = 0;
  }
  // one sample: its stamp [s], the guide wire's velocity [m/s] and drive force [N] (the force that acted since the
  // previous sample); true when it made an estimate (a repeated stamp is the same sample: ignored)
  bool update(double t, double v, double u) {
    if (!(std::isfinite(t) && std::isfinite(v) && std::isfinite(u))) {
      has_prev_ = false;
      return false;
    }
    if (has_prev_ && t <= prev_t_) return false;
    bool made = false;
    double h = t - prev_t_;
    if (has_prev_ && h <= p.max_gap) {
      double f;
      if (p.damping > 0.0) {
        double d = std::exp(-p.damping * h / p.mass);
        f = p.damping * (v - prev_v_ * d) / (1.0 - d) - u;
      } else {
        f = p.mass * (v - prev_v_) / h - u;
      }
      if (std::isfinite(f)) {
        load = f;
        stamp = t;
        valid = made = true;
        note_rate(t, std::fabs(f));
      }
    }
    has_prev_ = true;
    prev_t_ = t;
    prev_v_ = v;
    return made;
  }

  // [N] the hold's bound of this estimate at rest, |f| + z std (the supervisor adds stop_margin while it moves)
  double rest_bound(double z) const { return feed_rest_bound(load, p.std, z); }

  // [N] the load the feed still adds from now until it stands: |f| grows at `rate` while the wire moves, for the
  // sensing's latency and for the stop at the axis's largest deceleration a_max [m/s^2] from the wire's speed v
  // [m/s] (v^2 / (2 a_max) at a stiffness rate / v: rate v / (2 a_max)); 0 while |f| is not growing
  double stop_margin(double v, double a_max) const {
    if (!(rate > 0.0) || !(a_max > 0.0) || !std::isfinite(v)) return 0.0;
    return rate * (p.latency + std::fabs(v) / (2.0 * a_max));
  }

  FeedForceParams p;
  bool valid = false;
  double load = NAN;    // [N] the latest estimate
  double stamp = -kInf;  // [s] its sample's stamp
  double rate = 0.0;     // [N/s] d|f|/dt over the last rate_window (0 until the window has filled)

 private:
  // |f| over time in a ring; rate from the newest sample and the newest one at least rate_window older
  void note_rate(double t, double a) {
    hist_[n_hist_ % kHist] = {t, a};
    n_hist_ += 1;
    rate = 0.0;
    for (uint64_t k = 1; k < std::min<uint64_t>(n_hist_, kHist); ++k) {
      const auto& h = hist_[(n_hist_ - 1 - k) % kHist];
      if (t - h.first >= p.rate_window) {
        rate = (a - h.second) / (t - h.first);
        break;
      }
    }
  }
  static constexpr uint64_t kHist = 256;
  std::array<std::pair<double, double>, kHist> hist_{};
  uint64_t n_hist_ = 0;
  bool has_prev_ = false;
  double prev_t_ = 0.0, prev_v_ = 0.0;
};

struct SupervisorResult {
  V6 qdot{};
  std::string fault;
  bool stopped = false;
  std::vector<std::string> reasons;
  double force_bound = 0.0;
  double feed_bound = 0.0;  // [N] |feed load| + z std (0: no feed estimate this tick)
};

// supervisor rule input: the covariance must be one (validate.require_covariance: finite, symmetric,
// positive semi-definite), or the force limit's margin would be void
const char* check_cov(const double* c, std::string& d) {
  if (!all_finite(c, 4)) {
    d = "force covariance has a NaN or infinite value";
    return "non_finite";
  }
  double scale = std::max({std::fabs(c[0]), std::fabs(c[1]), std::fabs(c[2]), std::fabs(c[3])});
  if (std::fabs(c[1] - c[2]) > 1e-9 * std::max(scale, 1e-300)) {
    d = "force covariance is not symmetric";
    return "non_psd";
  }
  double a = c[0], dd = c[3], b = 0.5 * (c[1] + c[2]);
  double lmin = 0.5 * (a + dd) - std::sqrt(0.25 * (a - dd) * (a - dd) + b * b);
  if (a < 0.0 || dd < 0.0 || lmin < -1e-9 * scale) {
    d = "force covariance is not positive semi-definite";
    return "non_psd";
  }
  return "";
}

// The inputs of one check (supervisor.Supervisor.check's arguments, as one record).
struct SupervisorInput {
  double t = 0, js_stamp = 0, dt = 1e-3;
  V6 qdot{}, q{};
  bool has_cmd = false;
  double cmd_stamp = 0;
  int mode = IDLE;
  bool has_obs = false;
  double obs_stamp = 0;
  bool has_force = false, force_valid = false;
  // the latest estimate is invalid but carries a band: the force node's "no contact" verdict, a known zero force
  // whose covariance bounds every load the verdict admits (ctr_force.pipeline); it may release a hold
  bool force_zero_band = false;
  V3 force{};
  V4 force_cov{};
  const std::array<V6, 3>* J = nullptr;
  const V3* tip = nullptr;
  bool has_conditioning = false;
  double smin = 0, cond = 0;
  bool ramp = true;
  bool has_known = false;
  double known_stamp = 0;
  bool known_contact = false;
  bool has_feed = false;  // a current estimate of the guide wire's axial load (FeedForceObserver)
  double feed_load = 0;    // [N] its value (the sign says which motion unloads it)
  double feed_rest = 0;    // [N] FeedForceObserver::rest_bound, |f| + z std
  double feed_margin = 0;  // [N] FeedForceObserver::stop_margin
};

class Supervisor {
 public:
  Supervisor(JointLimits l, SupervisorParams p) : limits(l), params(p) {}
  void reset() {
    prev = {};
    force_latched = false;
    last_force_bound = 0.0;
    last_force_zero_ = false;
    last_feed_bound = 0.0;
    last_feed_load = 0.0;
    latched_rest_ = kInf;
    last_feed_static_ = 0.0;
  }

  SupervisorResult check(const SupervisorInput& in) {
    const SupervisorParams& p = params;
    SupervisorResult res;
    V6 c = in.qdot;
    std::string bad;
    auto add_bad = [&bad](const char* n) { bad += (bad.empty() ? "" : ", ") + std::string(n); };
    if (!all_finite(c)) add_bad("qdot");
    if (!all_finite(in.q)) add_bad("q");
    if (in.tip && !all_finite(*in.tip)) add_bad("tip");
    if (in.J) {
      double s = 0;
      for (auto& r : *in.J)
        for (double x : r) s += x;
      if (!std::isfinite(s)) add_bad("J");
    }
    if (!std::isfinite(in.t + in.js_stamp + in.dt + (in.has_cmd ? in.cmd_stamp : 0.0) +
                       (in.has_known ? in.known_stamp : 0.0)))
      add_bad("time/stamps");
    if (in.force_valid && in.has_force && !(all_finite(in.force) && all_finite(in.force_cov))) add_bad("force");
    if (!bad.empty()) {
      res.reasons.push_back("non-finite input: " + bad);
      res.stopped = true;
      prev = {};
      return res;
    }
    bool zero = false;
    double t = in.t;
    if (t - in.js_stamp >= p.joint_state_timeout) {
      res.fault = "measured_js stale: age " + fmt("%.4f", t - in.js_stamp) + " s >= " + repr(p.joint_state_timeout) +
                  " s";
      res.reasons.push_back(res.fault);
      zero = true;
    }
    if (!in.has_cmd || t - in.cmd_stamp >= p.command_timeout) {
      res.reasons.push_back("operator command stale or missing (>= " + fmt("%.3f", p.command_timeout) + " s)");
      zero = true;
    }
    if (in.mode == ADVANCE && (!in.has_obs || t - in.obs_stamp >= p.observation_timeout_advance)) {
      res.reasons.push_back("observation stale in ADVANCE (>= " + fmt("%.3f", p.observation_timeout_advance) +
                            " s): hold");
      zero = true;
    }
    double limit = in.mode == IDLE ? p.idle_force_limit : p.force_limit;
    if (force_latched) limit = std::min(limit, latched_limit_);
    // the tip-force hold: the image-based estimate's upper bound and, where the actuator's effort gives one, the
    // guide wire's axial load's (|f| + z std: an axial load on the wire is part of the tip force, which the
    // wire's shape does not show while the wire is straight), whichever is larger
    bool fresh = false;
    if (in.force_valid && in.has_force) {
      res.force_bound = force_upper_bound(in.force[0], in.force[1], in.force_cov, p.force_z);
      last_force_bound = res.force_bound;
      last_force_zero_ = false;
      fresh = true;
    } else if (in.has_force && in.force_zero_band && force_latched) {
      // a "no contact" verdict newer than the valid estimate the hold stands on: its band (across the wire; the
      // axial load is the feed observer's) replaces that estimate's bound where it is the tighter one, so it can
      // release a hold, never make one (a known zero's band can be wide, and says nothing new then)
      double zb = force_upper_bound(0.0, 0.0, in.force_cov, p.force_z);
      if (zb < last_force_bound) {
        res.force_bound = zb;
        last_force_bound = zb;
        last_force_zero_ = true;
        fresh = true;
      }
    }
    if (in.has_feed) {
      last_feed_static_ = in.feed_rest;
      res.feed_bound = in.feed_rest + in.feed_margin;
      last_feed_bound = res.feed_bound;
      last_feed_load = in.feed_load;
      fresh = true;
    }
    // latched at the bound (the stopping margin in it); released when the bound without the margin is below
    // force_release times the limit, or times that bound when the hold began if it was lower: a hold the margin
    // brought on early is not released by the feed's coming to rest, only by the load's falling (a retraction)
    if (fresh) {
      double b = std::max(last_force_bound, last_feed_bound);
      double b_rest = std::max(last_force_bound, last_feed_static_);
      if (b >= limit) {
        if (!force_latched) {
          latched_limit_ = limit;
          latched_rest_ = b_rest;
        }
        force_latched = true;
      } else if (b_rest < p.force_release * std::min(limit, latched_rest_)) {
        force_latched = false;
        latched_rest_ = kInf;
      }
    }
    // a hold by the axial load alone (the image-based bound below the release level) lets the wire be pulled
    // back: that motion is known to unload it; every other motion is held
    bool retreat_only = false;
    if (force_latched) {
      bool feed = last_feed_bound > last_force_bound;
      retreat_only = feed && last_force_bound < p.force_release * limit && last_feed_load != 0.0;
      res.reasons.push_back("tip force hold: upper bound " + fmt("%.4g", feed ? last_feed_bound : last_force_bound) +
                            (feed ? " N (the guide wire's axial load, from its actuator's effort)"
                                  : last_force_zero_ ? " N (latest estimate: no contact, within its band)"
                                                     : " N (latest valid estimate)") +
                            ", limit " + repr(limit) + " N in " + kModeNames[std::clamp(in.mode, 0, 3)] +
                            ", latched until below " + g3(p.force_release * std::min(limit, latched_rest_)) + " N" +
                            (retreat_only ? "; only the wire's retraction passes" : ""));
      if (!retreat_only) zero = true;
    }
    if (in.has_known && t - in.known_stamp >= p.force_sensing_timeout) {
      res.reasons.push_back("force sensing lost: no known tip force for " + fmt("%.3f", t - in.known_stamp) +
                            " s (>= " + repr(p.force_sensing_timeout) + " s), the last one " +
                            (in.known_contact ? "a contact" : "free") + ": hold");
      zero = true;
    }
    if (in.has_conditioning && (in.smin <= p.min_singular_value || in.cond >= p.max_condition)) {
      res.reasons.push_back("ill-conditioned Jacobian: sigma_min " + g3(in.smin) + ", cond " + g3(in.cond));
      zero = true;
    }
    if (zero) {
      res.stopped = true;
      prev = {};
      return res;
    }
    if (retreat_only) {  // the guide wire and the stent pusher against the load's direction, nothing else
      for (int i = 0; i < N; ++i)
        if (!((i == GUIDE_WIRE || i == STENT_PUSHER) && c[i] * last_feed_load > 0.0)) c[i] = prev[i] = 0.0;
      res.stopped = c[GUIDE_WIRE] == 0.0 && c[STENT_PUSHER] == 0.0;
    }
    static const char* names[N] = {"stage_x", "stage_y", "stage_z", "angle_tube", "stent_pusher", "guide_wire"};
    std::string into;
    for (int i = 0; i < N; ++i)
      if ((c[i] > 0 && in.q[i] >= limits.q_max[i]) || (c[i] < 0 && in.q[i] <= limits.q_min[i]))
        into += (into.empty() ? "" : ", ") + std::string(names[i]);
    if (!into.empty()) {
      res.reasons.push_back("joint limit: " + into);
      res.stopped = true;
      prev = {};
      return res;
    }
    double s = 1.0;
    for (int i = 0; i < N; ++i) {
      double ci = c[i];
      if (ci > 0) {
        if (ci * in.dt > limits.q_max[i] - in.q[i]) s = std::min(s, (limits.q_max[i] - in.q[i]) / (ci * in.dt));
      } else if (ci < 0) {
        if (-ci * in.dt > in.q[i] - limits.q_min[i]) s = std::min(s, (in.q[i] - limits.q_min[i]) / (-ci * in.dt));
      }
    }
    if (s < 1.0) {
      res.reasons.push_back("joint limit ahead: scaled " + g3(s));
      for (auto& x : c) x *= s;
    }
    if (in.tip && in.J) {
      std::string out;
      for (int k = 0; k < 3; ++k) {
        const V6& r = (*in.J)[k];
        double v = r[0] * c[0] + r[1] * c[1] + r[2] * c[2] + r[3] * c[3] + r[4] * c[4] + r[5] * c[5];
        if (((*in.tip)[k] >= p.workspace_max[k] && v > 0) || ((*in.tip)[k] <= p.workspace_min[k] && v < 0))
          out += (out.empty() ? "" : ",") + std::string(1, "xyz"[k]);
      }
      if (!out.empty()) {
        res.reasons.push_back("workspace: tip at/outside the box, moving out on axis " + out);
        res.stopped = true;
        prev = {};
        return res;
      }
    }
    s = 1.0;
    for (int i = 0; i < N; ++i)
      if (std::fabs(c[i]) > limits.v_max[i]) s = std::min(s, limits.v_max[i] / std::fabs(c[i]));
    if (s < 1.0) {
      res.reasons.push_back("velocity saturation: scaled " + g3(s));
      for (auto& x : c) x *= s;
    }
    if (in.ramp) {
      s = 1.0;
      for (int i = 0; i < N; ++i) {
        double d = std::fabs(c[i] - prev[i]);
        if (d > limits.a_max[i] * in.dt) s = std::min(s, limits.a_max[i] * in.dt / d);
      }
      if (s < 1.0) {
        res.reasons.push_back("acceleration saturation: scaled " + g3(s));
        for (int i = 0; i < N; ++i) c[i] = prev[i] + s * (c[i] - prev[i]);
      }
    }
    prev = c;
    res.qdot = c;
    return res;
  }

  JointLimits limits;
  SupervisorParams params;
  V6 prev{};
  bool force_latched = false;
  double last_force_bound = 0.0;
  bool last_force_zero_ = false;  // last_force_bound came from a "no contact" verdict's band
  double last_feed_bound = 0.0;
  double last_feed_load = 0.0;

 private:
  double latched_limit_ = kInf;
  double latched_rest_ = kInf;     // the bound without the stopping margin when the hold began
  double last_feed_static_ = 0.0;  // |f| + z std of the latest axial-load estimate
};

// ---------------------------------------------------------------------------------------------- modes.py
struct ModeContext {
  bool observation_valid = false;
  double observation_age = kInf;
  std::optional<double> tip_angle;
  bool inputs_healthy = true;
  std::string problem;
};

class ModeMachine {
 public:
  ModeMachine(double parallel_tolerance, double observation_max_age)
      : parallel_tolerance(parallel_tolerance), observation_max_age(observation_max_age) {
    if (!(std::isfinite(parallel_tolerance) && parallel_tolerance >= 0))
      throw std::invalid_argument("parallel_tolerance must be finite and >= 0 [rad]");
    if (!(observation_max_age > 0)) throw std::invalid_argument("observation_max_age must be > 0 [s]");
  }
  void fault(const std::string& reason) {
    if (mode != FAULT) {
      fault_reason = reason;
      set(FAULT, "FAULT: " + reason);
    }
  }
  // (accepted, message); dir: x_T in frame O (nullopt or zero keeps the current one)
  std::pair<bool, std::string> request(int m, const std::optional<V3>& dir, const ModeContext& ctx) {
    if (m < 0 || m > 3) return refuse("refused: unknown mode " + std::to_string(m) + " (expected 0..3)");
    std::optional<V3> new_dir = vessel_direction;
    if (dir) {
      const V3& v = *dir;
      if (!all_finite(v)) return refuse("refused: vessel_direction must be a finite 3-vector");
      if (v[0] != 0.0 || v[1] != 0.0 || v[2] != 0.0) {
        if (std::hypot(v[0], v[1]) <= 1e-12)
          return refuse("refused: vessel_direction: no component in the x_O-y_O plane (norm of (x, y) <= 1e-12)");
        double n = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        new_dir = V3{v[0] / n, v[1] / n, v[2] / n};
      }
    }
    if (m == FAULT) {
      fault("requested by the operator");
      return {true, message};
    }
    if (mode == FAULT) {
      if (m != IDLE)
        return refuse("refused: in FAULT (" + fault_reason + "); only a reset to IDLE is allowed");
      if (!ctx.inputs_healthy) return refuse("refused: cannot reset FAULT while inputs are unhealthy: " + ctx.problem);
      fault_reason.clear();
      vessel_direction = new_dir;
      return set(IDLE, "FAULT reset to IDLE");
    }
    if (m == IDLE) {
      vessel_direction = new_dir;
      return set(IDLE, "IDLE");
    }
    bool fresh = ctx.observation_valid && ctx.observation_age <= observation_max_age;
    if (!fresh)
      return refuse(std::string("refused: ") + kModeNames[m] + " needs a valid observation no older than " +
                    repr(observation_max_age) + " s (valid=" + (ctx.observation_valid ? "True" : "False") +
                    ", age=" + (std::isinf(ctx.observation_age) ? std::string("inf") : fmt("%.3f", ctx.observation_age)) +
                    " s)");
    if (m == ORIENT) {
      vessel_direction = new_dir;
      return set(ORIENT, "ORIENT");
    }
    if (!new_dir) return refuse("refused: ADVANCE needs a vessel direction x_T, and the operator has not set one");
    if (!ctx.tip_angle || !std::isfinite(*ctx.tip_angle)) return refuse("refused: ADVANCE needs a tip-angle estimate");
    double err = wrap_angle(target_angle(*new_dir) - *ctx.tip_angle);
    if (std::fabs(err) > parallel_tolerance)
      return refuse("refused: wire not parallel to x_T: |theta_L2 - target| = " + fmt("%.4f", std::fabs(err)) +
                    " rad > parallel_tolerance " + fmt("%.4f", parallel_tolerance) + " rad");
    vessel_direction = new_dir;
    return set(ADVANCE, "ADVANCE");
  }

  double parallel_tolerance, observation_max_age;
  int mode = IDLE;
  std::optional<V3> vessel_direction;
  std::string fault_reason, message;
  bool changed = false;

 private:
  std::pair<bool, std::string> set(int m, const std::string& msg) {
    if (m != mode) changed = true;
    mode = m;
    message = msg;
    return {true, msg};
  }
  std::pair<bool, std::string> refuse(const std::string& msg) {
    message = msg;
    return {false, msg};
  }
};

// ---------------------------------------------------------------------------------------------- core.py
struct CoreParams {
  double period = 1e-3;
  double estimator_gain = 0.5, estimator_history = 0.5;
  CorrectionGains correction;
  bool correction_enabled = true;
  bool has_free_orient = true;
  FreeOrientGains free_orient;
  bool contact_pivot = true;  // contact_orient_correction "pivot" (else "full")
  bool contact_guided = true;  // contact_advance "guided" (else "law")
  bool has_relief = false;     // contact_relief set: the stage servos the contact load (pivot / guided only)
  ReliefParams relief;
  // mode I through the hole (pivot): the guide wire's feed holds the tip along the wire (core.py); gain 0 = off
  double orient_feed_gain = 0.0, orient_feed_max_speed = 0.0;  // [1/s], [m/s]
  double tissue_clearance = 0.0;  // [m] A's least height above the tissue surface through the hole; 0 = off
  // mode II guided with the relief: the stage backs off along -x_T so that the straight wire's tip stays within
  // this of the x_T line (ControllerCore::advance_line); tolerance 0 = off
  double advance_line_tolerance = 0.0, advance_line_gain = 5.0, advance_line_max_speed = 0.3e-3;  // [m], [1/s], [m/s]
  double advance_line_max_travel = 1.0e-3;  // [m] the stage's back-off along -x_T in one ADVANCE stretch at most
  bool has_compensation = false;
  std::array<V3, 3> compensation{};
  double auto_orient_gain = 1.0, auto_orient_max_rate = 0.05, auto_orient_tolerance = 0.5 * M_PI / 180.0;
  double parallel_tolerance = 2.0 * M_PI / 180.0, observation_max_age = 0.3;
  bool observation_moves_with_stage = true;
  SupervisorParams supervisor;
  BacklashParams backlash;
  bool has_feed = false;  // feed_force set: the guide wire's axial load from measured_js effort joins the force hold
  FeedForceParams feed;
};

// A linearised robot model at tube joints qt0, with the law matrices pre-inverted by the slow side (core.py).
struct PreparedModel {
  V3 qt0{};                    // angle_tube, stent_pusher, guide_wire [m]
  V3 tip{};                    // B in frame O [m]
  double angle = 0.0;          // theta_L2 [rad]
  std::array<V3, 3> Jt{};      // rows x, y, z; columns the tube joints
  V3 at{};                     // d theta_L2 / d tube joints
  std::array<V6, 3> J{};       // 3x6
  bool has_Minv = false, has_Sinv = false;
  std::array<V4, 4> Minv{};    // mode I [J_s J_I; a_s a_I]^-1
  std::array<V3, 3> Sinv{};    // mode II stage block^-1
  double cond_orient_smin = 0, cond_orient = 0, cond_advance_smin = 0, cond_advance = 0;
};

struct ObservationIn {
  bool present = false, valid = false;
  V3 tip{};
  double tip_angle = 0.0, stamp = 0.0;
  double exit_angle = NAN;  // theta_L1 [rad] as vision saw it (NaN: not given); the contact relief's axis
  V3 exit = kNaN3;          // A [m], frame O (NaN: not given); with the tip, the tissue clearance
};

struct ForceIn {
  bool present = false, valid = false;
  V3 force{};
  V4 cov{};
  double stamp = 0.0;
};

struct CommandIn {
  bool present = false, enabled = false;
  double angle_rate = 0, feed_rate = 0, stent_rate = 0;
  V3 stage_velocity{};
  double stamp = -kInf;
};

struct KnownForceIn {
  bool present = false, contact = false;
  double stamp = 0.0;
};

// One measured_js sample of the guide wire for the axial-load observer: stamp [s], velocity [m/s], drive force [N].
struct FeedSample {
  double t = 0.0, v = 0.0, u = 0.0;
};
constexpr int kFeedSamples = 8;  // the samples since the previous tick the observer gets (the taker keeps them)

struct CoreInputs {
  V6 joints{};
  bool joints_ok = false;  // six finite values (the caller's parse)
  double joints_stamp = -kInf;
  // the guide wire's velocity and drive force of the newest samples, oldest first (the newest is joints_stamp's;
  // finite ones only): each is fed once to the axial-load observer (a tick that misses samples loses none)
  std::array<FeedSample, kFeedSamples> feed{};
  int n_feed = 0;
  ObservationIn observation;
  ForceIn force;
  CommandIn command;
  bool estop = false;
  KnownForceIn known_force;
  std::string model_error;  // the slow side's model failed to install this tick (reason; zero motion)
};

struct CoreState {
  int mode = IDLE;
  std::string fault, message;
  V3 tip_reference = kNaN3, tip_estimate = kNaN3;
  double tip_angle_estimate = NAN;
  std::vector<std::string> reasons;
  bool auto_orient = false, auto_orient_done = false;
  double force_bound = 0.0;
  double feed_load = NAN, feed_bound = 0.0;  // [N] FeedForceObserver's current estimate (NaN: none), its bound
  bool backlash_takeup = false;
  V3 carriage = kNaN3;
  bool in_contact = false, free_orient_gains = false;
};

class Core {
 public:
  Core(CoreParams p, JointLimits limits)
      : p(p),
        machine(p.parallel_tolerance, p.observation_max_age),
        supervisor(limits, p.supervisor),
        estimator(p.estimator_gain, p.estimator_history, p.period, 4),
        corrector(p.correction),
        contact(p.free_orient),
        backlash(p.backlash),
        feed(p.feed),
        encoders_(static_cast<int>(std::ceil(p.estimator_history / p.period)) + 1, 4) {}

  void set_model(const PreparedModel& m) {
    model_ = m;
    has_model_ = true;
  }
  bool has_model() const { return has_model_; }

  ModeContext context() const {
    ModeContext c;
    c.observation_valid = ctx_valid_;
    c.observation_age = ctx_valid_ ? t_ - ctx_stamp_ : kInf;
    if (ctx_angle_) c.tip_angle = *ctx_angle_;
    c.inputs_healthy = ctx_healthy_;
    c.problem = ctx_problem_;
    return c;
  }
  std::pair<bool, std::string> set_mode(int mode, const std::optional<V3>& dir) {
    return machine.request(mode, dir, context());
  }
  void set_auto_orient(bool on) { auto_orient = on; }

  std::pair<V6, CoreState> step(double t, const CoreInputs& in) {
    std::vector<std::string> reasons;
    bool bad_input = false;
    const double dt = p.period;
    t_ = t;
    const V6& q = in.joints;
    bool q_ok = in.joints_ok && all_finite(q) && std::isfinite(in.joints_stamp);
    double js_stamp = in.joints_stamp;
    if (in.estop) machine.fault("estop");
    if (!q_ok && !backlash.has) {
      CoreState st = base_state();
      st.reasons = {"waiting for the first measured_js"};
      return {V6{}, st};
    }
    if (!q_ok) reasons.push_back("non-finite or malformed measured_js");
    V3 carriage = backlash.carriage;
    if (q_ok) {
      carriage = backlash.update({q[0], q[1], q[2]});
      encoders_.append(js_stamp, {q[0], q[1], q[2], q[ANGLE_TUBE]});
      if (p.has_feed)
        for (int k = 0; k < std::min(in.n_feed, kFeedSamples); ++k)
          feed.update(in.feed[k].t, in.feed[k].v, in.feed[k].u);
    }
    const bool feed_now = p.has_feed && q_ok && feed.valid && feed.stamp == js_stamp;
    const double feed_v = in.n_feed > 0 ? in.feed[std::min(in.n_feed, kFeedSamples) - 1].v : 0.0;
    if (!in.model_error.empty()) {
      reasons.push_back("model: " + in.model_error);
      bad_input = true;
    }
    const ObservationIn& obs = in.observation;
    if (in.force.present && in.force.valid && !(in.force.stamp == force_last_.stamp && force_last_.present)) {
      force_prev_ = force_last_;  // the relief acts on the last two valid estimates (relief_velocity)
      force_last_ = in.force;
    }
    bool new_obs = obs.present && obs.valid && !(has_obs_stamp_ && obs.stamp == obs_stamp_);
    const PreparedModel* mdl = has_model_ ? &model_ : nullptr;
    if (q_ok && mdl) {
      V3 dq = {q[ANGLE_TUBE] - mdl->qt0[0], q[STENT_PUSHER] - mdl->qt0[1], q[GUIDE_WIRE] - mdl->qt0[2]};
      V4 pred{};
      for (int k = 0; k < 3; ++k)
        pred[k] = carriage[k] + mdl->tip[k] + mdl->Jt[k][0] * dq[0] + mdl->Jt[k][1] * dq[1] + mdl->Jt[k][2] * dq[2];
      pred[3] = mdl->angle + mdl->at[0] * dq[0] + mdl->at[1] * dq[1] + mdl->at[2] * dq[2];
      estimate_ = estimator.predict(js_stamp, pred);
      prediction_ = pred;
    }
    if (new_obs) {
      obs_stamp_ = obs.stamp;
      has_obs_stamp_ = true;
      V4 y = {obs.tip[0], obs.tip[1], obs.tip[2], obs.tip_angle};
      const std::optional<V4> enc_at = encoders_.at(obs.stamp);  // the joints at the image's stamp
      if (!all_finite(y) || !std::isfinite(obs.stamp)) {
        reasons.push_back("non-finite observation");
        bad_input = true;
      } else {
        bool ok = true;
        if (p.observation_moves_with_stage) {
          auto enc = enc_at;
          if (!enc) {
            auto latest = encoders_.latest();
            if (latest && obs.stamp - js_stamp >= 0.0 && obs.stamp - js_stamp <= 0.05) enc = latest;
          }
          if (!enc) {
            ok = false;
            reasons.push_back("observation stamp outside the joint-state history: not blended");
          } else {
            for (int k = 0; k < 3; ++k) y[k] += (*enc)[k];
          }
        }
        if (ok && estimator.observe(obs.stamp, y)) estimate_ = estimator.estimate();
      }
      measure_clearance(obs, enc_at);
    }
    const V4 est = estimate_;
    bool est_ok = all_finite(est);
    bool obs_ok = obs.present && obs.valid;
    double js_age = q_ok ? t - js_stamp : kInf;
    std::string problems;
    if (in.estop) problems = "estop";
    if (!q_ok || js_age >= p.supervisor.joint_state_timeout)
      problems += (problems.empty() ? "" : ", ") + std::string("measured_js stale or non-finite");
    ctx_valid_ = obs_ok && !bad_input;
    ctx_stamp_ = obs_ok ? obs.stamp : -kInf;
    ctx_angle_ = std::isfinite(est[3]) ? std::optional<double>(est[3]) : std::nullopt;
    ctx_healthy_ = problems.empty();
    ctx_problem_ = problems;
    ModeMachine& m = machine;
    if (m.changed) {
      m.changed = false;
      corrector.reset();
      auto_orient = auto_orient && m.mode == ORIENT;
      tip_ref_ = (m.mode == ORIENT || m.mode == ADVANCE) ? V3{est[0], est[1], est[2]} : kNaN3;
      orient_hold_ = m.mode == ORIENT ? tip_ref_ : kNaN3;
      if (m.mode != ORIENT && m.mode != ADVANCE) clearance_ = Clearance{};
      // mode II through a puncture (contact_advance guided): the wire slides through the hole and the vessel
      // guides the tip along x_T, so the stage holds for the whole interval (core.py "contact laws"); the
      // wire stays through the hole until pulled back past its length at the first guided entry
      bool inserted = has_guided_l2_ && q_ok && q[GUIDE_WIRE] >= guided_l2_ - kGuidedRetractMargin;
      // with the contact relief the load falls below the contact detector's threshold while the wire is still
      // through the hole: contact seen in ORIENT or ADVANCE holds until the mode leaves them
      if (m.mode != ORIENT && m.mode != ADVANCE) through_hole_ = false;
      guided_ = m.mode == ADVANCE && p.contact_guided && (in_hole() || inserted);
      if (guided_ && !inserted && q_ok) {
        guided_l2_ = q[GUIDE_WIRE];
        has_guided_l2_ = true;
      }
      if (m.mode == ORIENT) has_guided_l2_ = false;
      line_point_ = tip_ref_;
      line_stage0_ = q_ok && m.mode == ADVANCE ? V3{q[0], q[1], q[2]} : kNaN3;
    }
    V6 qdot{};
    const CommandIn& cmd = in.command;
    bool done = false;
    bool enabled = cmd.present && cmd.enabled && m.mode != FAULT;
    bool use_corr = p.correction_enabled && est_ok;
    std::string law_error;
    if (enabled && m.mode == IDLE) {
      qdot[0] = cmd.stage_velocity[0];
      qdot[1] = cmd.stage_velocity[1];
      qdot[2] = cmd.stage_velocity[2];
      if (qdot[0] != 0.0 || qdot[1] != 0.0 || qdot[2] != 0.0) has_guided_l2_ = false;
      qdot[STENT_PUSHER] = cmd.stent_rate;
      qdot[GUIDE_WIRE] = cmd.feed_rate;
      if (mdl && mdl->at[0] != 0.0) qdot[ANGLE_TUBE] = cmd.angle_rate / mdl->at[0];
    } else if (enabled && mdl && m.mode == ORIENT) {
      double rate = cmd.angle_rate;
      if (auto_orient && m.vessel_direction && std::isfinite(est[3])) {
        auto r = auto_orient_rate(est[3], target_angle(*m.vessel_direction), p.auto_orient_max_rate,
                                  p.auto_orient_gain, p.auto_orient_tolerance);
        rate = r.first;
        done = r.second;
      }
      // through the hole with the relief: the load, not the pivot's position correction, places the stage (the
      // two together relieve twice and overshoot); the held tip moves with the relief
      const bool relieve = p.has_relief && p.contact_pivot && in_hole();
      const V3 v_relief = relieve ? relief_velocity(t, relief_axis(obs, est[3]), reasons) : V3{0, 0, 0};
      if (relieve)
        for (int k = 0; k < 3; ++k) tip_ref_[k] += v_relief[k] * dt;
      V3 corr = use_corr && !relieve ? orient_correction(est, dt) : V3{0, 0, 0};
      if (!mdl->has_Minv) {
        law_error = "mode_orient: singular orient matrix [J_s J_I; a_s a_I]";
      } else {
        V4 x = mode_orient_rates(*mdl, corr, rate);
        qdot[0] = x[0] + v_relief[0];
        qdot[1] = x[1] + v_relief[1];
        qdot[2] = x[2] + v_relief[2];
        qdot[ANGLE_TUBE] = x[3];
        if (p.contact_pivot && in_hole()) qdot[GUIDE_WIRE] = orient_feed(est, est_ok);
      }
    } else if (enabled && mdl && m.mode == ADVANCE) {
      const V3 u = *m.vessel_direction;
      double feed = cmd.feed_rate, stent = cmd.stent_rate;
      if (!guided_) {
        V3 corr = use_corr ? corrector.advance({est[0], est[1], est[2]}, line_point_, u, dt) : V3{0, 0, 0};
        if (!mdl->has_Sinv) {
          law_error = "mode_advance: singular stage block J[:, 0:3]";
        } else {
          V3 s = mode_advance_stage(*mdl, u, feed, stent, corr);
          qdot[0] = s[0];
          qdot[1] = s[1];
          qdot[2] = s[2];
        }
      } else if (p.has_relief) {
        // guided through the hole: the stage relieves the load while the wire is fed along the vessel
        const V3 v = relief_velocity(t, relief_axis(obs, std::isfinite(est[3]) ? est[3] : target_angle(u)), reasons);
        const V3 back = q_ok ? advance_line(q, est, reasons) : V3{0.0, 0.0, 0.0};
        qdot[0] = v[0] + back[0];
        qdot[1] = v[1] + back[1];
        qdot[2] = v[2] + back[2];
      }
      if (law_error.empty()) {
        qdot[STENT_PUSHER] = stent;
        qdot[GUIDE_WIRE] = feed;
      }
    } else if (enabled && !mdl) {
      reasons.push_back("no kinematic model yet");
    }
    if (!law_error.empty()) {
      reasons.push_back(law_error);
      qdot = {};
    }
    if (p.has_compensation && (m.mode == ORIENT || m.mode == ADVANCE)) qdot = compensate(qdot, p.compensation);
    if (q_ok && (m.mode == ORIENT || m.mode == ADVANCE)) hold_clearance(q, qdot, m.mode, reasons);
    if (!all_finite(qdot)) {
      reasons.push_back("non-finite command from the law (operator command or model)");
      bad_input = true;
      qdot = {};
    }
    bool takeup = false;
    if (q_ok && enabled && backlash.enabled()) {
      auto [stage, tk] = backlash.plan({qdot[0], qdot[1], qdot[2]}, dt);
      takeup = tk;
      if (takeup) {
        qdot = {stage[0], stage[1], stage[2], 0.0, 0.0, 0.0};
        static const char* names[3] = {"stage_x", "stage_y", "stage_z"};
        std::string axes;
        for (int i = 0; i < 3; ++i)
          if (backlash.active[i]) axes += (axes.empty() ? "" : ",") + std::string(names[i]);
        reasons.push_back("backlash take-up on " + axes + ": tubes and other axes held");
      } else {
        qdot[0] = stage[0];
        qdot[1] = stage[1];
        qdot[2] = stage[2];
      }
    }
    const ForceIn& force = in.force;
    SupervisorInput si;
    si.t = t;
    si.qdot = qdot;
    if (q_ok) {
      si.q = q;
    } else {
      si.q.fill(NAN);
    }
    si.js_stamp = q_ok ? js_stamp : -kInf;
    si.has_cmd = cmd.present;
    si.cmd_stamp = cmd.stamp;
    si.mode = m.mode;
    si.dt = dt;
    si.has_obs = obs_ok;
    si.obs_stamp = obs.stamp;
    si.has_force = force.present;
    si.force_valid = force.present && force.valid;
    {
      std::string d;
      si.force_zero_band = force.present && !force.valid && !*check_cov(force.cov.data(), d) &&
                           force.cov[0] + force.cov[3] > 0.0;
    }
    si.force = force.force;
    si.force_cov = force.cov;
    si.J = mdl ? &mdl->J : nullptr;
    V3 tip3 = {est[0], est[1], est[2]};
    si.tip = est_ok ? &tip3 : nullptr;
    if (enabled && mdl && !takeup && (m.mode == ORIENT || m.mode == ADVANCE)) {
      si.has_conditioning = true;
      si.smin = m.mode == ORIENT ? mdl->cond_orient_smin : mdl->cond_advance_smin;
      si.cond = m.mode == ORIENT ? mdl->cond_orient : mdl->cond_advance;
    }
    si.ramp = !takeup;
    si.has_known = in.known_force.present;
    si.known_stamp = in.known_force.stamp;
    si.known_contact = in.known_force.present && in.known_force.contact;
    si.has_feed = feed_now;
    si.feed_load = feed.load;
    si.feed_rest = feed.rest_bound(p.supervisor.force_z);
    si.feed_margin = feed_now ? feed.stop_margin(feed_v, supervisor.limits.a_max[GUIDE_WIRE]) : 0.0;
    SupervisorResult res = supervisor.check(si);
    if (!res.fault.empty()) m.fault(res.fault);
    reasons.insert(reasons.end(), res.reasons.begin(), res.reasons.end());
    if (p.has_free_orient) {
      bool known = force.present && force.valid;
      bool free = !contact.update(t, known ? res.force_bound : NAN) && m.mode == ORIENT && !auto_orient;
      if (p.has_relief && contact.in_contact && (m.mode == ORIENT || m.mode == ADVANCE)) through_hole_ = true;
      free = free && !through_hole_;
      if (free != free_gains_) {
        free_gains_ = free;
        estimator.gain = free ? p.free_orient.estimator_gain : p.estimator_gain;
        corrector.gains = free ? p.free_orient.correction : p.correction;
      }
    }
    V6 out = res.qdot;
    if (m.mode == FAULT || !q_ok || bad_input) out = {};
    CoreState st = base_state();
    st.tip_estimate = {est[0], est[1], est[2]};
    st.tip_angle_estimate = est[3];
    st.reasons = std::move(reasons);
    st.auto_orient = auto_orient;
    st.auto_orient_done = done;
    st.force_bound = res.force_bound;
    st.feed_load = feed_now ? feed.load : NAN;
    st.feed_bound = res.feed_bound;
    st.backlash_takeup = takeup;
    st.carriage = backlash.has ? carriage : kNaN3;
    st.in_contact = p.has_free_orient && contact.in_contact;
    st.free_orient_gains = free_gains_;
    return {out, st};
  }

  static constexpr double kGuidedRetractMargin = 0.05e-3;  // [m] core.GUIDED_RETRACT_MARGIN

  CoreParams p;
  ModeMachine machine;
  Supervisor supervisor;
  TipEstimator estimator;
  TipCorrector corrector;
  ContactDetector contact;
  BacklashModel backlash;
  FeedForceObserver feed;
  bool auto_orient = false;

 private:
  CoreState base_state() const {
    CoreState st;
    st.mode = machine.mode;
    st.fault = machine.fault_reason;
    st.message = machine.message;
    st.tip_reference = tip_ref_;
    return st;
  }

  // the wire through the hole, as far as the tick knows: the contact detector's state, or (with the relief,
  // which unloads the wire below its threshold; through_hole_ is set only then) contact seen earlier in this
  // ORIENT / ADVANCE stretch
  bool in_hole() const { return p.has_free_orient && (contact.in_contact || through_hole_); }

  // Tissue clearance through the hole (not in the seeds).  Mode I turns the wire about the hole towards x_T and
  // the relief straightens it, and both lower the angle tube's end A towards the tissue surface (the vessel lies in
  // it, along x_T).  The wire between A and the hole then lies on the surface, where a few um more of stage travel
  // press it onto the tissue at the contact's stiffness, not the wire's (hundreds of mN that the shape does not
  // show).  The surface is taken as the line along x_T through the tip B where this ORIENT / ADVANCE stretch
  // first saw it (fixed in W0 through the encoders): B is in the vessel, at most its seat's depth (tens of um)
  // below the surface, so this line is that much low and the clearance includes it.  (Vision's hole point is
  // not used: on a wire nearly straight through the hole its kink can sit a millimetre off along the wire.)
  // h = s n . (A - B0), n = x_T turned +90 deg in frame O's xy plane, s the side A was on at that first sight:
  // measured at each observation (A and B in the same image) and carried to now with the encoders' stage and angle
  // tube travel since its stamp (A moves with the stage, and along theta_L1 with the angle tube).
  struct Clearance {
    double side = 0.0;        // +-1 from the first sight in this stretch, 0 before
    double ex = 0, ey = 0;    // (cos, sin) theta_L1 at the last measurement: A's direction of travel with the tube
    double ax = NAN, ay = NAN;  // [m] A - B0 (x, y, frame W0) at it (NaN: none yet); A's height is n . (ax, ay)
    V3 anchor{};              // B0 [m], frame W0
    V4 enc{};                 // stage x, y, z, angle tube [m] at the measurement's stamp
  };
  // x_T turned +90 deg in frame O's xy plane, unit, times `side`; nullopt without a usable x_T
  std::optional<std::array<double, 2>> surface_normal(double side) const {
    if (!machine.vessel_direction) return std::nullopt;
    const V3& u = *machine.vessel_direction;
    const double nu = std::hypot(u[0], u[1]);
    if (!(nu > 0.0)) return std::nullopt;
    return std::array<double, 2>{-side * u[1] / nu, side * u[0] / nu};
  }
  void measure_clearance(const ObservationIn& obs, const std::optional<V4>& enc) {
    const ModeMachine& m = machine;
    if (!(p.tissue_clearance > 0.0 || p.advance_line_tolerance > 0.0) || !(m.mode == ORIENT || m.mode == ADVANCE) ||
        !enc)
      return;
    if (!all_finite(obs.exit) || !all_finite(obs.tip) || !std::isfinite(obs.exit_angle)) return;
    if (!surface_normal(1.0)) return;
    if (clearance_.side == 0.0) {
      const V3& u = *m.vessel_direction;
      for (int k = 0; k < 3; ++k) clearance_.anchor[k] = obs.tip[k] + (*enc)[k];
      const double d0 = -u[1] * (obs.exit[0] - obs.tip[0]) + u[0] * (obs.exit[1] - obs.tip[1]);
      clearance_.side = d0 >= 0.0 ? 1.0 : -1.0;
    }
    clearance_.ax = obs.exit[0] + (*enc)[0] - clearance_.anchor[0];
    clearance_.ay = obs.exit[1] + (*enc)[1] - clearance_.anchor[1];
    clearance_.ex = std::cos(obs.exit_angle);
    clearance_.ey = std::sin(obs.exit_angle);
    clearance_.enc = *enc;
  }
  // The rule: with A predicted below tissue_clearance, a command that moves A further towards the surface holds
  // the stage and the angle tube (in mode I also the feed, which is coupled to them); moves away pass.
  // A - B0 now [m] (x, y, frame W0): the last measurement carried on with the joints q (A moves with the stage, and
  // along theta_L1 with the angle tube); nullopt before a measurement
  std::optional<std::array<double, 2>> exit_offset(const V6& q) const {
    if (!std::isfinite(clearance_.ax)) return std::nullopt;
    const double dl = q[ANGLE_TUBE] - clearance_.enc[3];
    return std::array<double, 2>{clearance_.ax + q[0] - clearance_.enc[0] + dl * clearance_.ex,
                                 clearance_.ay + q[1] - clearance_.enc[1] + dl * clearance_.ey};
  }
  void hold_clearance(const V6& q, V6& qdot, int mode, std::vector<std::string>& reasons) const {
    if (!(p.tissue_clearance > 0.0)) return;
    const auto n = surface_normal(clearance_.side);
    const auto a = exit_offset(q);
    if (!n || !a) return;
    const double ex = clearance_.ex, ey = clearance_.ey;
    const double h = (*n)[0] * (*a)[0] + (*n)[1] * (*a)[1];
    const double v = (*n)[0] * (qdot[0] + qdot[ANGLE_TUBE] * ex) + (*n)[1] * (qdot[1] + qdot[ANGLE_TUBE] * ey);
    if (!(h < p.tissue_clearance) || !(v < 0.0)) return;
    qdot[0] = qdot[1] = qdot[2] = qdot[ANGLE_TUBE] = 0.0;
    if (mode == ORIENT) qdot[GUIDE_WIRE] = 0.0;
    reasons.push_back("tissue clearance: the angle tube's end " + g3(h * 1e6) + " um above the tissue surface (min " +
                      g3(p.tissue_clearance * 1e6) + " um), its motion towards it held");
  }

  // Mode II guided, with the relief (not in the seeds): the relieved wire is straight from A through the hole, so
  // its tip runs off the x_T line into the vessel at the slope h / d (A at height h above the line, d behind the
  // hole along x_T): at L beyond the hole, L h / d below it (docs/limitations.md).  A cannot go lower (the
  // tissue clearance), but it can go back: the stage backs off along -x_T, which keeps h and lengthens d, until
  // L h / d is at most advance_line_tolerance: v = -min(gain (d_req - d), gain (max_travel - b), max_speed) x_T,
  // d_req = L h / tolerance, b the back-off since ADVANCE began, never forwards; beyond max_travel (the
  // microscope's view, the stage's range) the tip leaves the line again, at the smaller slope.  h, d from the
  // clearance's measurement (A and the tip B0 where the stretch first saw it, the line through B0 along x_T
  // standing for the hole's), L = (B_est - B0) . x_T from the tip estimate [m, W0].
  V3 advance_line(const V6& q, const V4& est, std::vector<std::string>& reasons) const {
    const V3 none{0.0, 0.0, 0.0};
    if (!(p.advance_line_tolerance > 0.0)) return none;
    const auto n = surface_normal(clearance_.side);
    const auto a = exit_offset(q);
    if (!n || !a || !all_finite(est)) return none;
    const double ux = clearance_.side * (*n)[1], uy = -clearance_.side * (*n)[0];  // x_T, unit (n is it turned)
    const double h = (*n)[0] * (*a)[0] + (*n)[1] * (*a)[1];
    const double d = -((*a)[0] * ux + (*a)[1] * uy);
    const double L = (est[0] - clearance_.anchor[0]) * ux + (est[1] - clearance_.anchor[1]) * uy;
    if (!(h > 0.0) || !(d > 0.0) || !(L > 0.0)) return none;
    const double d_req = L * h / p.advance_line_tolerance;
    if (!(d_req > d) || !all_finite(line_stage0_)) return none;
    const double b = -((q[0] - line_stage0_[0]) * ux + (q[1] - line_stage0_[1]) * uy);
    const double to_line = p.advance_line_gain * (d_req - d);
    const double to_limit = p.advance_line_gain * (p.advance_line_max_travel - b);
    const double speed = std::max(std::min({to_line, to_limit, p.advance_line_max_speed}), 0.0);
    const std::string off = g3(L * h / d * 1e6) + " um off the line, tolerance " +
                            g3(p.advance_line_tolerance * 1e6) + " um";
    if (to_limit < to_line && to_limit < p.advance_line_max_speed)
      reasons.push_back("advance line: the stage's back-off at its limit (" + g3(b * 1e3) + " of " +
                        g3(p.advance_line_max_travel * 1e3) + " mm), the tip " + off);
    else
      reasons.push_back("advance line: the stage backs off along x_T at " + g3(speed * 1e3) + " mm/s, the tip " + off);
    return {-speed * ux, -speed * uy, 0.0};
  }

  // The relief's axis [rad]: the wire's exit tangent theta_L1 at A as vision last saw it (the unloaded wire's
  // line through the hole), else `fallback` (the tip angle estimate)
  static double relief_axis(const ObservationIn& obs, double fallback) {
    return obs.present && obs.valid && std::isfinite(obs.exit_angle) ? obs.exit_angle : fallback;
  }

  // The relief law on the last two valid force estimates: each gives laws.contact_relief's velocity, and the
  // stage takes the smaller of the two when they point the same way, else holds.  One frame's outlier (a hole
  // vision misplaced) then never moves the stage, nor reverses it into a backlash take-up; the cost is one
  // camera frame.  An invalid frame between them changes nothing (a relief that switched off and on with every
  // failed fit would reverse the stage into backlash take-ups).  Zero, with the reason, when the latest valid
  // estimate is older than max_age; zero while the one before it is older than twice that.
  V3 relief_velocity(double t, double axis_angle, std::vector<std::string>& reasons) const {
    auto fresh = [&](const ForceIn& e, double max_age) {
      const double age = t - e.stamp;
      return e.present && e.valid && age <= max_age && age >= -p.relief.max_age;
    };
    const ForceIn& f = force_last_;
    if (!fresh(f, p.relief.max_age) || !std::isfinite(axis_angle)) {
      reasons.push_back("contact relief: no valid force estimate within " + g3(p.relief.max_age) +
                        " s, stage held");
      return {0.0, 0.0, 0.0};
    }
    const ForceIn& prev = force_prev_;
    if (!fresh(prev, 2.0 * p.relief.max_age)) return {0.0, 0.0, 0.0};  // (the history holds distinct stamps)
    const V3 v1 = contact_relief(f.force, f.cov, axis_angle, p.supervisor.force_z, p.relief);
    const V3 v0 = contact_relief(prev.force, prev.cov, axis_angle, p.supervisor.force_z, p.relief);
    const double dot = v1[0] * v0[0] + v1[1] * v0[1];
    if (!(dot > 0.0)) {
      if (v1[0] != 0.0 || v1[1] != 0.0)
        if (v0[0] != 0.0 || v0[1] != 0.0)
          reasons.push_back("contact relief: the last two force estimates disagree, stage held");
      return {0.0, 0.0, 0.0};
    }
    return std::hypot(v1[0], v1[1]) <= std::hypot(v0[0], v0[1]) ? v1 : v0;
  }

  // Mode I through the hole: the wire slides through the hole as it turns (the stage's pivot and relief change the
  // wire's length between the exit and the hole), which carries the tip along the wire.  The feed takes the tip
  // back along the wire's direction (cos, sin of theta_L2) towards where ORIENT found it: rate -gain * e,
  // e = (B_est - B_hold) . t, limited to max_speed [m/s].  Across the wire the tip swings with the turn (an
  // unloaded wire turns about the hole), which the feed cannot and the stage must not take back.
  double orient_feed(const V4& est, bool est_ok) const {
    if (!(p.orient_feed_gain > 0.0) || !est_ok || !all_finite(orient_hold_)) return 0.0;
    const double e = (est[0] - orient_hold_[0]) * std::cos(est[3]) + (est[1] - orient_hold_[1]) * std::sin(est[3]);
    const double v = -p.orient_feed_gain * e;
    return std::max(-p.orient_feed_max_speed, std::min(p.orient_feed_max_speed, v));
  }

  V3 orient_correction(const V4& est, double dt) {
    // in contact, "pivot": the model's own tip (before vision blending) onto the held tip (core.py)
    if (in_hole() && p.contact_pivot)
      return corrector.orient({prediction_[0], prediction_[1], prediction_[2]}, tip_ref_, dt);
    return corrector.orient({est[0], est[1], est[2]}, tip_ref_, dt);
  }

 public:
  // Mode I (seed 000 eq. 24): (stage x, y, z, angle tube) rates solving [J_s J_I; a_s a_I] x = [v_c; rate]
  static V4 mode_orient_rates(const PreparedModel& m, const V3& corr, double rate) {
    V4 rhs = {corr[0], corr[1], corr[2], rate};
    V4 x{};
    for (int r = 0; r < 4; ++r)
      x[r] = m.Minv[r][0] * rhs[0] + m.Minv[r][1] * rhs[1] + m.Minv[r][2] * rhs[2] + m.Minv[r][3] * rhs[3];
    return x;
  }
  // Mode II (seed 000 eq. 27): stage rates J_s^-1 (v x_T + v_c - J_l l dot), l dot = (0, stent, feed), v = feed
  static V3 mode_advance_stage(const PreparedModel& m, const V3& u, double feed, double stent, const V3& corr) {
    V3 target{};
    for (int k = 0; k < 3; ++k) target[k] = feed * u[k] - m.Jt[k][1] * stent - m.Jt[k][2] * feed + corr[k];
    V3 s{};
    for (int r = 0; r < 3; ++r) s[r] = m.Sinv[r][0] * target[0] + m.Sinv[r][1] * target[1] + m.Sinv[r][2] * target[2];
    return s;
  }

 private:
  PreparedModel model_;
  bool has_model_ = false;
  SampleHistory encoders_;  // stage x, y, z and angle tube [m] from measured_js
  Clearance clearance_;
  V3 line_stage0_ = kNaN3;  // the stage [m] where this ADVANCE stretch began (the advance line's travel)
  V4 estimate_ = {NAN, NAN, NAN, NAN};
  V4 prediction_ = {NAN, NAN, NAN, NAN};
  double t_ = -kInf;
  double obs_stamp_ = 0.0;
  bool has_obs_stamp_ = false;
  V3 tip_ref_ = kNaN3, line_point_ = kNaN3;
  V3 orient_hold_ = kNaN3;  // mode I: the tip estimate where ORIENT began (W) [m]: orient_feed's reference
  bool guided_ = false;
  bool through_hole_ = false;
  ForceIn force_last_, force_prev_;  // the newest two force estimates (distinct stamps)
  double guided_l2_ = 0.0;
  bool has_guided_l2_ = false;
  bool free_gains_ = false;
  bool ctx_valid_ = false, ctx_healthy_ = true;
  double ctx_stamp_ = -kInf;
  std::optional<double> ctx_angle_;
  std::string ctx_problem_;
};

// ---------------------------------------------------------------------------------------------- the node's tick
struct JointsIn {
  V6 q{};
  double stamp = 0.0;
  bool has_feed = false;  // the guide wire's velocity [m/s] and effort [N] were in the message, finite
  double feed_v = 0.0, feed_u = 0.0;
  std::array<FeedSample, kFeedSamples> feed{};  // this and the previous samples with has_feed, oldest first
  int n_feed = 0;
};

struct ModeRequest {
  uint64_t id = 0;
  int kind = 0;  // 0: set_mode, 1: toggle auto-orient
  int mode = 0;
  bool has_dir = false;
  V3 dir{};
};

struct ModeAnswer {
  uint64_t id = 0;
  bool accepted = false;
  std::string message;
};

// The tick's book of the operator's requests: each carried out once (a toggle carried out twice undoes itself),
// its answer handed back when the answer slot is free (maybe some ticks later).
struct RequestLedger {
  uint64_t executed = 0, answered = 0;
  ModeAnswer pending;
  bool due(uint64_t id) const { return id > executed; }
  void record(const ModeAnswer& a) {
    pending = a;
    executed = a.id;
  }
  // write(answer) -> bool: false when the slot was busy (tried again at the next call)
  template <class W>
  void answer(W&& write) {
    if (executed > answered && write(pending)) answered = executed;
  }
};

struct TickSnapshot {
  CoreState state;
  V6 qdot{};
  JointsIn joints;
  bool has_joints = false;
  std::optional<V3> vessel_direction;
  ModeContext context;
  uint64_t ticks = 0;
  double t = 0.0;
  bool estop = false, known_force = false;
};

// The controller node's real-time part: the Core at 1 kHz, its inputs taken by the taker thread, servo_jv
// published by the publisher thread (controller_node.py documents the node).
class ControllerRt {
 public:
  struct Settings {
    double period = 1e-3;
    double joint_state_timeout = 0.02;  // also the stale-on-arrival bound of measured_js
    double command_timeout = 0.09;      // stale-on-arrival bound of operator/command
    double max_input_age = 1.0;         // force/estimate, measured_cf
    double max_future = 0.05;
    int priority = 20, io_priority = 0;
  };

  ControllerRt(CoreParams p, JointLimits limits, std::vector<std::string> names, Settings s)
      : core_(p, limits), names_(std::move(names)), s_(s) {
    sensor_msgs__msg__JointState__init(&js_msg_);
    ctr_msgs__msg__OperatorCommand__init(&cmd_msg_);
    ctr_msgs__msg__TipForce__init(&force_msg_);
    geometry_msgs__msg__WrenchStamped__init(&cf_msg_);
    std_msgs__msg__Bool__init(&estop_msg_);
  }
  ~ControllerRt() {
    stop();
    sensor_msgs__msg__JointState__fini(&js_msg_);
    ctr_msgs__msg__OperatorCommand__fini(&cmd_msg_);
    ctr_msgs__msg__TipForce__fini(&force_msg_);
    geometry_msgs__msg__WrenchStamped__fini(&cf_msg_);
    std_msgs__msg__Bool__fini(&estop_msg_);
  }

  void start(uintptr_t context, uintptr_t clock, uintptr_t js, uintptr_t cmd, uintptr_t estop, uintptr_t force,
             uintptr_t cf, uintptr_t servo_pub,
             const std::map<std::string, std::pair<std::string, std::string>>& taps = {}, bool manual = false) {
    manual_ = manual;
    clock_.set(clock);
    ch_servo_ = pub_.add("servo_jv", servo_pub, names_, false, true, false);
    pub_.enable_taps(taps, ctr_rt::kTapSlots, ctr_rt::kTapSlotSize);
    taker_.add(js, [this](rcl_subscription_t* s) { take_js(s); });
    taker_.add(cmd, [this](rcl_subscription_t* s) { take_cmd(s); });
    taker_.add(estop, [this](rcl_subscription_t* s) { take_estop(s); });
    taker_.add(force, [this](rcl_subscription_t* s) { take_force(s); });
    taker_.add(cf, [this](rcl_subscription_t* s) { take_cf(s); });
    pub_.start(s_.io_priority, "ctl-publish");
    taker_.start(context, s_.io_priority, "ctl-take");
    if (!manual_)
      loop_.start(s_.period, s_.priority, 50, [this](int n, double t) { tick(n, t); }, 0.005, &clock_,
                  "ctl-tick");
  }
  // Manual mode (start(..., manual=true): no tick thread; the taker and publisher run as always): one tick now,
  // on the caller's thread, at the node clock's time; returns its joint velocities.  For tests that step the
  // node's compiled tick against a recorded input stream (the same tick the loop runs, same hand-overs).
  V6 tick_once() {
    if (!manual_) throw std::logic_error("tick_once: the loop runs on its own thread (start without manual)");
    tick(0, clock_.now());
    return last_qdot_;
  }
  void stop() {
    loop_.stop();
    taker_.stop();
    pub_.stop();
  }

  // the slow side's hand-overs (Python thread; a busy slot never blocks the tick)
  void set_model(const PreparedModel& m) { model_.write(m); }
  void set_observation(const ObservationIn& o) { obs_.write(o); }
  // a mode request answered by the tick within a few periods: (accepted, message); (false, "...") on timeout
  std::pair<bool, std::string> request(int kind, int mode, const std::optional<V3>& dir, double timeout) {
    ModeRequest r;
    r.id = ++req_id_;
    r.kind = kind;
    r.mode = mode;
    r.has_dir = dir.has_value();
    if (dir) r.dir = *dir;
    req_.write(r);
    double t_end = ctr_rt::monotonic_now() + timeout;
    while (ctr_rt::monotonic_now() < t_end) {
      ModeAnswer a = answer_.read();
      if (a.id == r.id) return {a.accepted, a.message};
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    return {false, "refused: the control loop did not answer within " + fmt("%.3f", timeout) + " s"};
  }
  TickSnapshot snapshot() { return snap_.read(); }
  // node-clock time [s] at which the taker received the last (up to 64) valid force/estimate messages
  std::vector<double> force_arrivals() {
    std::lock_guard<std::mutex> lk(arrivals_m_);
    return force_arrivals_;
  }
  ctr_rt::RtLoop& loop() { return loop_; }
  ctr_rt::DropCounts& drops() { return drops_; }
  ctr_rt::JointStatePublisher& publisher() { return pub_; }

 private:
  // ---- taker thread: validate, then hand over (ctr_control.controller_node documents each input's rules)
  const char* stamp_cause(const builtin_interfaces__msg__Time& st, double max_age, double now, std::string& d,
                          double& t) {
    t = ctr_rt::stamp_seconds(st);
    return ctr_rt::check_stamp(t, now, max_age, s_.max_future, d);
  }

  // validate.require_in_order: a stamp older than the previous accepted one of the same stream
  static const char* out_of_order(double t, bool has_previous, double previous, std::string& d) {
    if (!has_previous || t >= previous) return "";
    d = "stamp " + fmt("%.6f", t) + " s is older than the previous one (" + fmt("%.6f", previous) + " s)";
    return "out_of_order";
  }

  void take_js(rcl_subscription_t* sub) {
    ctr_rt::take_all(sub, js_msg_, [this](sensor_msgs__msg__JointState& m) {
      double now = clock_.now(), t;
      std::string d;
      const char* cause = stamp_cause(m.header.stamp, s_.joint_state_timeout, now, d, t);
      JointsIn j;
      if (!*cause) cause = parse_joints(m, j, d);
      if (!*cause) cause = out_of_order(t, has_js_, last_js_, d);
      if (*cause) {
        drops_.drop("measured_js", cause, d);
        return;
      }
      j.stamp = t;
      last_js_ = t;
      has_js_ = true;
      if (j.has_feed) {  // the newest kFeedSamples, so that the tick's observer sees every one
        if (n_feed_ == kFeedSamples) std::rotate(feed_.begin(), feed_.begin() + 1, feed_.end());
        else n_feed_ += 1;
        feed_[n_feed_ - 1] = FeedSample{t, j.feed_v, j.feed_u};
      } else {
        n_feed_ = 0;
      }
      j.feed = feed_;
      j.n_feed = n_feed_;
      js_.write(j);
      drops_.ok("measured_js");  // each one: the diagnostics' accepted count is exact at any moment
    });
  }

  // positions of the six joints (required) and the guide wire's velocity and effort (optional: both arrays as long
  // as the names and finite, else j.has_feed false)
  const char* parse_joints(const sensor_msgs__msg__JointState& m, JointsIn& j, std::string& d) {
    V6& q = j.q;
    size_t n = m.name.size;
    for (size_t a = 0; a < n; ++a)
      for (size_t b = 0; b < a; ++b)
        if (ctr_rt::c_str(m.name.data[a]) == ctr_rt::c_str(m.name.data[b])) {
          d = "duplicate joint names";
          return "bad_names";
        }
    if (m.position.size != n) {
      d = std::to_string(n) + " names but " + std::to_string(m.position.size) + " position values";
      return "bad_size";
    }
    for (int i = 0; i < N; ++i) {
      size_t k = 0;
      while (k < n && ctr_rt::c_str(m.name.data[k]) != names_[i]) ++k;
      if (k == n) {
        d = "joint '" + names_[i] + "' missing from position";
        return "missing_joint";
      }
      q[i] = m.position.data[k];
      if (!std::isfinite(q[i])) {
        d = "position of '" + names_[i] + "' is not finite";
        return "non_finite";
      }
      if (i == GUIDE_WIRE && m.velocity.size == n && m.effort.size == n) {
        j.feed_v = m.velocity.data[k];
        j.feed_u = m.effort.data[k];
        j.has_feed = std::isfinite(j.feed_v) && std::isfinite(j.feed_u);
      }
    }
    return "";
  }

  void take_cmd(rcl_subscription_t* sub) {
    ctr_rt::take_all(sub, cmd_msg_, [this](ctr_msgs__msg__OperatorCommand& m) {
      double now = clock_.now(), t;
      std::string d;
      const char* cause = stamp_cause(m.header.stamp, s_.command_timeout, now, d, t);
      if (!*cause && !(std::isfinite(m.angle_rate) && std::isfinite(m.feed_rate) && std::isfinite(m.stent_rate) &&
                       std::isfinite(m.stage_velocity[0]) && std::isfinite(m.stage_velocity[1]) &&
                       std::isfinite(m.stage_velocity[2]))) {
        cause = "non_finite";
        d = "operator command has a NaN or infinite value";
      }
      if (*cause) {
        drops_.drop("operator/command", cause, d);
        return;
      }
      CommandIn c;
      c.present = true;
      c.enabled = m.enabled;
      c.angle_rate = m.angle_rate;
      c.feed_rate = m.feed_rate;
      c.stent_rate = m.stent_rate;
      c.stage_velocity = {m.stage_velocity[0], m.stage_velocity[1], m.stage_velocity[2]};
      c.stamp = t;
      cmd_.write(c);
      drops_.ok("operator/command");
    });
  }

  void take_estop(rcl_subscription_t* sub) {
    ctr_rt::take_all(sub, estop_msg_, [this](std_msgs__msg__Bool& m) {
      estop_.store(m.data);
      drops_.ok("estop");
    });
  }

  void take_force(rcl_subscription_t* sub) {
    ctr_rt::take_all(sub, force_msg_, [this](ctr_msgs__msg__TipForce& m) {
      double now = clock_.now(), t;
      std::string d;
      const char* cause = stamp_cause(m.header.stamp, s_.max_input_age, now, d, t);
      if (!*cause && m.valid) {
        if (!(std::isfinite(m.force.x) && std::isfinite(m.force.y) && std::isfinite(m.force.z))) {
          cause = "non_finite";
          d = "force has a NaN or infinite value";
        } else {
          cause = check_cov(m.covariance, d);
        }
      }
      if (*cause) {
        drops_.drop("force/estimate", cause, d);
        return;
      }
      {
        std::lock_guard<std::mutex> lk(arrivals_m_);
        if (force_arrivals_.size() >= 64) force_arrivals_.erase(force_arrivals_.begin());
        force_arrivals_.push_back(now);
      }
      ForceIn f;
      f.present = true;
      f.valid = m.valid;
      f.force = {m.force.x, m.force.y, m.force.z};
      f.cov = {m.covariance[0], m.covariance[1], m.covariance[2], m.covariance[3]};
      f.stamp = t;
      force_.write(f);
      drops_.ok("force/estimate");
    });
  }

  void take_cf(rcl_subscription_t* sub) {
    ctr_rt::take_all(sub, cf_msg_, [this](geometry_msgs__msg__WrenchStamped& m) {
      double now = clock_.now(), t;
      std::string d;
      const char* cause = stamp_cause(m.header.stamp, s_.max_input_age, now, d, t);
      const auto& f = m.wrench.force;
      if (!*cause && !(std::isfinite(f.x) && std::isfinite(f.y) && std::isfinite(f.z))) {
        cause = "non_finite";
        d = "measured_cf has a NaN or infinite value";
      }
      if (!*cause && ctr_rt::c_str(m.header.frame_id) != "ctr_O") {
        cause = "bad_frame";
        d = "frame_id is '" + ctr_rt::c_str(m.header.frame_id) + "', expected 'ctr_O'";
      }
      if (!*cause) cause = out_of_order(t, has_cf_, last_cf_, d);
      if (*cause) {
        drops_.drop("measured_cf", cause, d);
        return;
      }
      last_cf_ = t;
      has_cf_ = true;
      KnownForceIn k;
      k.present = true;
      k.contact = f.x != 0.0 || f.y != 0.0 || f.z != 0.0;
      k.stamp = t;
      cf_.write(k);
      drops_.ok("measured_cf");
    });
  }

  // ---- the tick
  void tick(int, double now) {
    JointsIn j;
    if (js_.try_read(j, js_seen_)) {
      joints_ = j;
      has_joints_ = true;
    }
    cmd_.try_read(cmd_in_, cmd_seen_);
    if (force_.try_read(force_in_, force_seen_)) note_latency(force_lat_, now - force_in_.stamp);
    cf_.try_read(cf_in_, cf_seen_);
    if (obs_.try_read(obs_in_, obs_seen_) && obs_in_.valid) note_latency(obs_lat_, now - obs_in_.stamp);
    PreparedModel m;
    if (model_.try_read(m, model_seen_)) core_.set_model(m);
    ModeRequest r;
    if (req_.try_read(r, req_seen_)) pending_ = r;
    if (ledger_.due(pending_.id)) {
      std::pair<bool, std::string> a;
      if (pending_.kind == 0) {
        a = core_.set_mode(pending_.mode, pending_.has_dir ? std::optional<V3>(pending_.dir) : std::nullopt);
      } else {
        const ModeMachine& mm = core_.machine;
        if (!core_.auto_orient && (mm.mode != ORIENT || !mm.vessel_direction)) {
          a = {false, std::string("refused: auto-orient needs ORIENT and a vessel direction (mode ") +
                          kModeNames[mm.mode] + ", x_T " + (mm.vessel_direction ? "set" : "unset") + ")"};
        } else {
          core_.set_auto_orient(!core_.auto_orient);
          a = {true, std::string("auto-orient ") + (core_.auto_orient ? "on" : "off")};
        }
      }
      ledger_.record(ModeAnswer{pending_.id, a.first, a.second});
    }
    ledger_.answer([this](const ModeAnswer& a) { return answer_.try_write(a); });
    CoreInputs in;
    in.joints = joints_.q;
    in.joints_ok = has_joints_;
    in.joints_stamp = has_joints_ ? joints_.stamp : -kInf;
    in.feed = joints_.feed;
    in.n_feed = has_joints_ ? joints_.n_feed : 0;
    in.observation = obs_in_;
    in.force = force_in_;
    in.command = cmd_in_;
    in.estop = estop_.load();
    in.known_force = cf_in_;
    auto [qdot, st] = core_.step(now, in);
    last_qdot_ = qdot;
    ctr_rt::JointSample s;
    s.stamp = now;
    s.velocity = qdot;
    pub_.offer(ch_servo_, s);
    ticks_ += 1;
    TickSnapshot snap;
    snap.state = std::move(st);
    snap.qdot = qdot;
    snap.joints = joints_;
    snap.has_joints = has_joints_;
    snap.vessel_direction = core_.machine.vessel_direction;
    snap.context = core_.context();
    snap.ticks = ticks_;
    snap.t = now;
    snap.estop = in.estop;
    snap.known_force = cf_in_.present;
    // for Python's 50 Hz side: every 5th tick (each copy allocates its strings), at once after a change, and
    // every tick when a test steps the tick (manual: the slow side then reads the joints of the previous tick)
    if (manual_ || ticks_ % 5 == 0 || snap.state.mode != last_snap_mode_ || ledger_.answered != last_snap_answer_) {
      if (snap_.try_write(snap)) {
        last_snap_mode_ = snap.state.mode;
        last_snap_answer_ = ledger_.answered;
      }
    }
  }

  // the latency chain's last link: the tick that first used an observation / a force estimate, minus its stamp
  // (the image's) [s], the last 256 of each, for the node's diagnostics
  struct LatencyRing {
    std::array<std::atomic<double>, 256> v{};
    std::atomic<uint64_t> n{0};
  };
  static void note_latency(LatencyRing& r, double x) {
    uint64_t k = r.n.load(std::memory_order_relaxed);
    r.v[k % 256].store(x, std::memory_order_relaxed);
    r.n.store(k + 1, std::memory_order_release);
  }
  static std::vector<double> latencies(const LatencyRing& r) {
    uint64_t n = r.n.load(std::memory_order_acquire);
    std::vector<double> out;
    for (uint64_t k = n > 256 ? n - 256 : 0; k < n; ++k) out.push_back(r.v[k % 256].load(std::memory_order_relaxed));
    return out;
  }

 public:
  std::vector<double> observation_latencies() const { return latencies(obs_lat_); }
  std::vector<double> force_latencies() const { return latencies(force_lat_); }

 private:
  LatencyRing obs_lat_, force_lat_;
  Core core_;
  std::vector<std::string> names_;
  Settings s_;
  ctr_rt::NodeClock clock_;
  ctr_rt::RtLoop loop_;
  ctr_rt::Taker taker_;
  ctr_rt::JointStatePublisher pub_;
  ctr_rt::DropCounts drops_;
  int ch_servo_ = -1;
  // taker-side state and messages
  sensor_msgs__msg__JointState js_msg_{};
  ctr_msgs__msg__OperatorCommand cmd_msg_{};
  ctr_msgs__msg__TipForce force_msg_{};
  geometry_msgs__msg__WrenchStamped cf_msg_{};
  std_msgs__msg__Bool estop_msg_{};
  double last_js_ = 0.0, last_cf_ = 0.0;
  bool has_js_ = false, has_cf_ = false;
  std::array<FeedSample, kFeedSamples> feed_{};  // the taker's newest guide-wire samples (JointsIn::feed)
  int n_feed_ = 0;
  // hand-over slots
  ctr_rt::Slot<JointsIn> js_;
  ctr_rt::Slot<CommandIn> cmd_;
  ctr_rt::Slot<ForceIn> force_;
  ctr_rt::Slot<KnownForceIn> cf_;
  ctr_rt::Slot<ObservationIn> obs_;
  ctr_rt::Slot<PreparedModel> model_;
  ctr_rt::Slot<ModeRequest> req_;
  ctr_rt::Slot<ModeAnswer> answer_;
  ctr_rt::Slot<TickSnapshot> snap_;
  std::atomic<bool> estop_{false};
  std::atomic<uint64_t> req_id_{0};
  std::mutex arrivals_m_;
  std::vector<double> force_arrivals_;
  // tick-side state
  uint64_t js_seen_ = 0, cmd_seen_ = 0, force_seen_ = 0, cf_seen_ = 0, obs_seen_ = 0, model_seen_ = 0, req_seen_ = 0;
  JointsIn joints_;
  bool has_joints_ = false;
  CommandIn cmd_in_;
  ForceIn force_in_;
  KnownForceIn cf_in_;
  ObservationIn obs_in_;
  ModeRequest pending_;
  RequestLedger ledger_;
  uint64_t ticks_ = 0;
  bool manual_ = false;  // start(manual): tick_once steps the tick, no loop thread
  V6 last_qdot_{};
  int last_snap_mode_ = -1;
  uint64_t last_snap_answer_ = 0;
};

// ---------------------------------------------------------------------------------------------- bindings
// the first three values of a sequence (a tip estimate may carry its angle as a fourth)
V3 first3(py::handle h, const char* what) {
  py::list s = py::module_::import("builtins").attr("list")(h);
  if (s.size() < 3) throw py::value_error(std::string(what) + ": expected at least 3 values, got " +
                                          std::to_string(s.size()));
  return {s[0].cast<double>(), s[1].cast<double>(), s[2].cast<double>()};
}

// a sequence of floats (list, tuple, numpy array) into exactly K doubles; NaN-padded when shorter is allowed
template <size_t K>
std::array<double, K> floats(py::handle h) {
  std::array<double, K> a{};
  if (py::isinstance<py::array>(h)) {
    auto v = py::cast<py::array_t<double, py::array::c_style | py::array::forcecast>>(h);
    if (static_cast<size_t>(v.size()) != K) throw py::value_error("expected " + std::to_string(K) + " values");
    for (size_t i = 0; i < K; ++i) a[i] = v.data()[i];
    return a;
  }
  py::sequence s = py::reinterpret_borrow<py::sequence>(h);
  if (s.size() != K) throw py::value_error("expected " + std::to_string(K) + " values");
  for (size_t i = 0; i < K; ++i) a[i] = s[i].cast<double>();
  return a;
}

template <size_t K>
py::list lst(const std::array<double, K>& a) {
  py::list l;
  for (double x : a) l.append(x);
  return l;
}

// x_T from Python: None -> keep; anything that is not 3 numbers -> NaN (refused by the machine with its reason)
std::optional<V3> opt_v3(py::handle h) {
  if (h.is_none()) return std::nullopt;
  try {
    return floats<3>(h);
  } catch (std::exception&) {
    PyErr_Clear();
    return V3{NAN, NAN, NAN};
  }
}

py::dict state_dict(const CoreState& s) {
  py::dict d;
  d["mode"] = s.mode;
  d["fault"] = s.fault;
  d["message"] = s.message;
  d["tip_reference"] = py::make_tuple(s.tip_reference[0], s.tip_reference[1], s.tip_reference[2]);
  d["tip_estimate"] = py::make_tuple(s.tip_estimate[0], s.tip_estimate[1], s.tip_estimate[2]);
  d["tip_angle_estimate"] = s.tip_angle_estimate;
  d["reasons"] = s.reasons;
  d["auto_orient"] = s.auto_orient;
  d["auto_orient_done"] = s.auto_orient_done;
  d["force_bound"] = s.force_bound;
  d["feed_load"] = s.feed_load;
  d["feed_bound"] = s.feed_bound;
  d["backlash_takeup"] = s.backlash_takeup;
  d["carriage"] = py::make_tuple(s.carriage[0], s.carriage[1], s.carriage[2]);
  d["in_contact"] = s.in_contact;
  d["free_orient_gains"] = s.free_orient_gains;
  return d;
}

py::dict context_dict(const ModeContext& c) {
  py::dict d;
  d["observation_valid"] = c.observation_valid;
  d["observation_age"] = c.observation_age;
  d["tip_angle"] = c.tip_angle ? py::cast(*c.tip_angle) : py::none();
  d["inputs_healthy"] = c.inputs_healthy;
  d["problem"] = c.problem;
  return d;
}

ModeContext context_from(py::handle h) {
  ModeContext c;
  if (h.is_none()) return c;
  c.observation_valid = h.attr("observation_valid").cast<bool>();
  c.observation_age = h.attr("observation_age").cast<double>();
  py::object a = h.attr("tip_angle");
  if (!a.is_none()) c.tip_angle = a.cast<double>();
  c.inputs_healthy = h.attr("inputs_healthy").cast<bool>();
  c.problem = h.attr("problem").cast<std::string>();
  return c;
}

CoreInputs inputs_from(py::handle in, py::handle model_error) {
  CoreInputs c;
  py::object j = in.attr("joints");
  try {
    py::sequence s = py::reinterpret_borrow<py::sequence>(py::module_::import("builtins").attr("list")(j));
    if (s.size() == N) {
      for (int i = 0; i < N; ++i) c.joints[i] = s[i].cast<double>();
      c.joints_ok = true;
    }
  } catch (py::error_already_set&) {
    c.joints_ok = false;
  } catch (py::cast_error&) {
    c.joints_ok = false;
  }
  try {
    c.joints_stamp = in.attr("joints_stamp").cast<double>();
  } catch (py::cast_error&) {
    c.joints_ok = false;
  }
  py::object jv = py::getattr(in, "joint_velocity", py::none()), je = py::getattr(in, "joint_effort", py::none());
  if (!jv.is_none() && !je.is_none()) {
    try {
      py::sequence sv = py::reinterpret_borrow<py::sequence>(py::module_::import("builtins").attr("list")(jv));
      py::sequence se = py::reinterpret_borrow<py::sequence>(py::module_::import("builtins").attr("list")(je));
      if (sv.size() == N && se.size() == N) {
        FeedSample f{c.joints_stamp, sv[GUIDE_WIRE].cast<double>(), se[GUIDE_WIRE].cast<double>()};
        c.n_feed = std::isfinite(f.v) && std::isfinite(f.u) ? 1 : 0;
        c.feed[0] = f;
      }
    } catch (py::error_already_set&) {
      c.n_feed = 0;
    } catch (py::cast_error&) {
      c.n_feed = 0;
    }
  }
  py::object o = in.attr("observation");
  if (!o.is_none()) {
    c.observation.present = true;
    c.observation.valid = o.attr("valid").cast<bool>();
    c.observation.stamp = o.attr("stamp").cast<double>();
    c.observation.tip_angle = NAN;
    c.observation.tip = kNaN3;
    try {
      py::sequence t = py::reinterpret_borrow<py::sequence>(py::module_::import("builtins").attr("list")(o.attr("tip")));
      c.observation.tip = {t[0].cast<double>(), t[1].cast<double>(), t.size() > 2 ? t[2].cast<double>() : 0.0};
      c.observation.tip_angle = o.attr("tip_angle").cast<double>();
      py::object ea = o.attr("exit_angle");
      c.observation.exit_angle = ea.is_none() ? NAN : ea.cast<double>();
      c.observation.exit = opt_v3(o.attr("exit")).value_or(kNaN3);
    } catch (std::exception&) {
      c.observation.tip = kNaN3;
    }
  }
  py::object f = in.attr("force");
  if (!f.is_none()) {
    c.force.present = true;
    c.force.valid = f.attr("valid").cast<bool>();
    c.force.stamp = f.attr("stamp").cast<double>();
    py::object fv = f.attr("force");
    auto v = py::cast<py::array_t<double, py::array::c_style | py::array::forcecast>>(fv);
    for (int k = 0; k < 3 && k < v.size(); ++k) c.force.force[k] = v.data()[k];
    auto cv = py::cast<py::array_t<double, py::array::c_style | py::array::forcecast>>(f.attr("covariance"));
    for (int k = 0; k < 4 && k < cv.size(); ++k) c.force.cov[k] = cv.data()[k];
  }
  py::object cm = in.attr("command");
  if (!cm.is_none()) {
    c.command.present = true;
    c.command.enabled = cm.attr("enabled").cast<bool>();
    c.command.angle_rate = cm.attr("angle_rate").cast<double>();
    c.command.feed_rate = cm.attr("feed_rate").cast<double>();
    c.command.stent_rate = cm.attr("stent_rate").cast<double>();
    c.command.stage_velocity = floats<3>(cm.attr("stage_velocity"));
    c.command.stamp = cm.attr("stamp").cast<double>();
  }
  c.estop = in.attr("estop").cast<bool>();
  py::object k = in.attr("known_force");
  if (!k.is_none()) {
    c.known_force.present = true;
    c.known_force.stamp = k.attr("stamp").cast<double>();
    c.known_force.contact = k.attr("contact").cast<bool>();
  }
  if (!model_error.is_none()) c.model_error = model_error.cast<std::string>();
  return c;
}

std::array<V6, 3> mat3x6(py::handle h) {
  auto a = py::cast<py::array_t<double, py::array::c_style | py::array::forcecast>>(h);
  if (a.ndim() != 2 || a.shape(0) != 3 || a.shape(1) != N) throw py::value_error("J: expected a 3x6 matrix");
  std::array<V6, 3> J{};
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < N; ++c) J[r][c] = a.at(r, c);
  return J;
}

template <size_t R, size_t C>
std::array<std::array<double, C>, R> mat(py::handle h, const char* what) {
  auto a = py::cast<py::array_t<double, py::array::c_style | py::array::forcecast>>(h);
  if (a.ndim() != 2 || a.shape(0) != static_cast<py::ssize_t>(R) || a.shape(1) != static_cast<py::ssize_t>(C))
    throw py::value_error(std::string(what) + ": wrong shape");
  std::array<std::array<double, C>, R> m{};
  for (size_t r = 0; r < R; ++r)
    for (size_t c = 0; c < C; ++c) m[r][c] = a.at(r, c);
  return m;
}

SupervisorResult check_py(Supervisor& s, double t, py::handle qdot, py::handle q, double js_stamp, py::handle cmd_stamp,
                          int mode, double dt, py::handle obs_stamp, py::handle force, py::handle force_cov,
                          py::handle /*force_stamp*/, bool force_valid, py::handle J, py::handle tip,
                          py::handle conditioning, bool ramp, py::handle known_force_stamp, bool known_force_contact,
                          py::handle feed_load, double feed_std, double feed_margin, bool force_zero_band) {
  SupervisorInput in;
  in.t = t;
  in.qdot = floats<N>(qdot);
  in.q = floats<N>(q);
  in.js_stamp = js_stamp;
  in.has_cmd = !cmd_stamp.is_none();
  if (in.has_cmd) in.cmd_stamp = cmd_stamp.cast<double>();
  in.mode = mode;
  in.dt = dt;
  in.has_obs = !obs_stamp.is_none();
  if (in.has_obs) in.obs_stamp = obs_stamp.cast<double>();
  in.has_force = !force.is_none();
  in.force_valid = force_valid;
  in.force_zero_band = force_zero_band;
  if (in.has_force) {
    auto f = py::cast<py::array_t<double, py::array::c_style | py::array::forcecast>>(force);
    for (int k = 0; k < 3 && k < f.size(); ++k) in.force[k] = f.data()[k];
    if (!force_cov.is_none()) {
      auto c = py::cast<py::array_t<double, py::array::c_style | py::array::forcecast>>(force_cov);
      for (int k = 0; k < 4 && k < c.size(); ++k) in.force_cov[k] = c.data()[k];
    }
  }
  std::array<V6, 3> Jm{};
  if (!J.is_none()) {
    Jm = mat3x6(J);
    in.J = &Jm;
  }
  V3 tp{};
  if (!tip.is_none()) {
    tp = floats<3>(tip);
    in.tip = &tp;
  }
  if (!conditioning.is_none()) {
    py::sequence c = py::reinterpret_borrow<py::sequence>(conditioning);
    in.has_conditioning = true;
    in.smin = c[0].cast<double>();
    in.cond = c[1].cast<double>();
  }
  in.ramp = ramp;
  in.has_known = !known_force_stamp.is_none();
  if (in.has_known) in.known_stamp = known_force_stamp.cast<double>();
  in.known_contact = known_force_contact;
  in.has_feed = !feed_load.is_none();
  if (in.has_feed) in.feed_load = feed_load.cast<double>();
  in.feed_rest = feed_rest_bound(in.feed_load, feed_std, s.params.force_z);
  in.feed_margin = feed_margin;
  return s.check(in);
}

}  // namespace

#include "ctr_common/rt_bindings.hpp"

// A force estimate from Python: (force (x, y, 0) [N], its 2x2 row-major covariance [N^2]); ValueError naming `what`.
std::pair<V3, V4> force_and_covariance(py::handle force, py::handle cov, const char* what) {
  auto f = py::cast<py::array_t<double, py::array::c_style | py::array::forcecast>>(force);
  auto c = py::cast<py::array_t<double, py::array::c_style | py::array::forcecast>>(cov);
  if (f.size() < 2 || c.size() != 4) throw py::value_error(std::string(what) + ": need force (2,) and a 2x2 covariance");
  return {V3{f.data()[0], f.data()[1], 0.0}, V4{c.data()[0], c.data()[1], c.data()[2], c.data()[3]}};
}

PYBIND11_MODULE(_core, m) {
  m.doc() = "The controller's compiled 1 kHz tick (ctr_control.core, laws, supervisor, backlash, modes bind it).";
  m.attr("GUIDED_RETRACT_MARGIN") = Core::kGuidedRetractMargin;

  py::class_<CorrectionGains>(m, "CorrectionGains")
      .def(py::init([](double kp, double ki, double il, double ms) { return CorrectionGains{kp, ki, il, ms}; }),
           py::arg("kp"), py::arg("ki"), py::arg("integral_limit"), py::arg("max_speed"))
      .def_readwrite("kp", &CorrectionGains::kp)
      .def_readwrite("ki", &CorrectionGains::ki)
      .def_readwrite("integral_limit", &CorrectionGains::integral_limit)
      .def_readwrite("max_speed", &CorrectionGains::max_speed)
      .def("__eq__", [](const CorrectionGains& g, py::object o) {   // equal to any gains with the same values
        try {
          return g.kp == o.attr("kp").cast<double>() && g.ki == o.attr("ki").cast<double>() &&
                 g.integral_limit == o.attr("integral_limit").cast<double>() &&
                 g.max_speed == o.attr("max_speed").cast<double>();
        } catch (std::exception&) {
          return false;
        }
      });

  py::class_<TipCorrector>(m, "TipCorrector")
      .def(py::init<CorrectionGains>())
      .def("reset", &TipCorrector::reset)
      .def_property_readonly("integral", [](const TipCorrector& c) { return lst(c.integral()); })
      .def_readwrite("gains", &TipCorrector::gains)
      .def("orient", [](TipCorrector& c, py::handle est, py::handle ref, double dt) {
             return lst(c.orient(first3(est, "tip_estimate"), first3(ref, "tip_reference"), dt));
           })
      .def("advance", [](TipCorrector& c, py::handle est, py::handle line, py::handle u, double dt) {
        return lst(c.advance(first3(est, "tip_estimate"), first3(line, "line_point"), first3(u, "x_T_unit"), dt));
      });

  py::class_<SampleHistory>(m, "SampleHistory")
      .def(py::init<int, int>(), py::arg("capacity"), py::arg("dim"))
      .def("clear", &SampleHistory::clear)
      .def("append",
           [](SampleHistory& h, double t, py::handle s) {
             py::list l = py::module_::import("builtins").attr("list")(s);
             V4 v{};
             for (size_t i = 0; i < l.size() && i < 4; ++i) v[i] = l[i].cast<double>();
             h.append(t, v);
           })
      .def_property_readonly("dim", &SampleHistory::dim)
      .def_property_readonly("latest",
                             [](const SampleHistory& h) -> py::object {
                               auto v = h.latest();
                               if (!v) return py::none();
                               py::list l;
                               for (int i = 0; i < h.dim(); ++i) l.append((*v)[i]);
                               return l;
                             })
      .def("at", [](const SampleHistory& h, double stamp) -> py::object {
        auto v = h.at(stamp);
        if (!v) return py::none();
        py::list l;
        for (int i = 0; i < h.dim(); ++i) l.append((*v)[i]);
        return l;
      });

  py::class_<TipEstimator>(m, "TipEstimator")
      .def(py::init<double, double, double, int>(), py::arg("gain"), py::arg("history"), py::arg("period"),
           py::arg("dim"))
      .def_readwrite("gain", &TipEstimator::gain)
      .def_property_readonly("dim", &TipEstimator::dim)
      .def("reset", &TipEstimator::reset)
      .def_property_readonly("offset",
                             [](const TipEstimator& e) {
                               py::list l;
                               for (int i = 0; i < e.dim(); ++i) l.append(e.offset[i]);
                               return l;
                             })
      .def_property_readonly("prediction",
                             [](const TipEstimator& e) {
                               py::list l;
                               for (int i = 0; i < e.dim(); ++i) l.append(e.prediction[i]);
                               return l;
                             })
      .def_property_readonly("estimate",
                             [](const TipEstimator& e) {
                               py::list l;
                               V4 x = e.estimate();
                               for (int i = 0; i < e.dim(); ++i) l.append(x[i]);
                               return l;
                             })
      .def("predict",
           [](TipEstimator& e, double t, py::handle p) {
             py::list l = py::module_::import("builtins").attr("list")(p);
             V4 v{};
             for (size_t i = 0; i < l.size() && i < 4; ++i) v[i] = l[i].cast<double>();
             V4 x = e.predict(t, v);
             py::list out;
             for (int i = 0; i < e.dim(); ++i) out.append(x[i]);
             return out;
           })
      .def("observe", [](TipEstimator& e, double stamp, py::handle y, py::handle mask) {
        py::list l = py::module_::import("builtins").attr("list")(y);
        V4 v{};
        for (size_t i = 0; i < l.size() && i < 4; ++i) v[i] = l[i].cast<double>();
        if (mask.is_none()) return e.observe(stamp, v);
        std::array<bool, 4> mk{};
        py::list ml = py::module_::import("builtins").attr("list")(mask);
        for (size_t i = 0; i < ml.size() && i < 4; ++i) mk[i] = py::bool_(ml[i]);
        return e.observe(stamp, v, &mk);
      }, py::arg("stamp"), py::arg("observation"), py::arg("mask") = py::none());

  py::class_<FreeOrientGains>(m, "FreeOrientGains")
      .def(py::init([](double on, double off, double hold, double g, CorrectionGains c) {
             return FreeOrientGains{on, off, hold, g, c};
           }),
           py::arg("force_on"), py::arg("force_off"), py::arg("hold"), py::arg("estimator_gain"), py::arg("correction"));

  py::class_<ContactDetector>(m, "ContactDetector")
      .def(py::init<FreeOrientGains>())
      .def_readonly("in_contact", &ContactDetector::in_contact)
      .def("update", &ContactDetector::update, py::arg("t"), py::arg("force_bound"));

  m.def("auto_orient_rate", &auto_orient_rate, py::arg("tip_angle"), py::arg("target"), py::arg("max_rate"),
        py::arg("gain"), py::arg("tolerance"));
  m.def("wrap_angle", &wrap_angle);
  m.def("target_angle", [](py::handle u) { return target_angle(floats<3>(u)); });
  m.def("apply_compensation", [](py::handle qdot, py::handle C) {   // seed eq. 28 on the stage part
    V6 q = compensate(floats<N>(qdot), mat<3, 3>(C, "compensation"));
    py::array_t<double> a(N);
    for (int i = 0; i < N; ++i) a.mutable_data()[i] = q[i];
    return a;
  });

  py::class_<BacklashParams>(m, "BacklashParams")
      .def(py::init([](py::handle w, double s, double a, double r, double tol) {
             return BacklashParams{floats<3>(w), s, a, r, tol};
           }),
           py::arg("widths"), py::arg("takeup_speed"), py::arg("takeup_acceleration"), py::arg("reverse_speed"),
           py::arg("tolerance"));

  py::class_<BacklashModel>(m, "BacklashModel")
      .def(py::init<BacklashParams>())
      .def_property_readonly("enabled", &BacklashModel::enabled)
      .def_property_readonly("half", [](const BacklashModel& b) { return lst(b.half); })
      .def_property_readonly("carriage",
                             [](const BacklashModel& b) -> py::object {
                               if (!b.has) return py::none();
                               return lst(b.carriage);
                             })
      .def_property_readonly("motor",
                             [](const BacklashModel& b) -> py::object {
                               if (!b.has) return py::none();
                               return lst(b.motor);
                             })
      .def_property_readonly("active", [](const BacklashModel& b) {
        return std::vector<int>(b.active.begin(), b.active.end());
      })
      .def("reset",
           [](BacklashModel& b, py::handle motor, py::handle engaged) {
             std::array<int, 3> e{};
             if (!engaged.is_none()) {
               py::list l = py::module_::import("builtins").attr("list")(engaged);
               for (int i = 0; i < 3; ++i) e[i] = l[i].cast<int>();
             }
             b.reset(floats<3>(motor), e);
           },
           py::arg("motor"), py::arg("engaged") = py::none())
      .def("update", [](BacklashModel& b, py::handle motor) { return lst(b.update(floats<3>(motor))); })
      .def("remaining", &BacklashModel::remaining)
      .def("plan", [](BacklashModel& b, py::handle v, double dt) {
        auto [out, takeup] = b.plan(floats<3>(v), dt);
        return py::make_tuple(lst(out), takeup);
      });

  py::class_<JointLimits>(m, "JointLimits")
      .def(py::init([](py::handle a, py::handle b, py::handle c, py::handle d) {
        return JointLimits{floats<N>(a), floats<N>(b), floats<N>(c), floats<N>(d)};
      }));

  py::class_<SupervisorParams>(m, "SupervisorParams")
      .def(py::init([](py::kwargs kw) {
        SupervisorParams p;
        auto get = [&kw](const char* k, double& dst) {
          if (kw.contains(k)) dst = kw[k].cast<double>();
        };
        get("command_timeout", p.command_timeout);
        get("observation_timeout_advance", p.observation_timeout_advance);
        get("joint_state_timeout", p.joint_state_timeout);
        get("force_limit", p.force_limit);
        get("idle_force_limit", p.idle_force_limit);
        get("force_z", p.force_z);
        get("force_release", p.force_release);
        get("force_sensing_timeout", p.force_sensing_timeout);
        get("min_singular_value", p.min_singular_value);
        get("max_condition", p.max_condition);
        if (kw.contains("workspace_min")) p.workspace_min = floats<3>(kw["workspace_min"]);
        if (kw.contains("workspace_max")) p.workspace_max = floats<3>(kw["workspace_max"]);
        return p;
      }))
      .def_readwrite("force_limit", &SupervisorParams::force_limit)
      .def_readwrite("force_sensing_timeout", &SupervisorParams::force_sensing_timeout)
      .def_readwrite("joint_state_timeout", &SupervisorParams::joint_state_timeout);

  py::class_<SupervisorResult>(m, "SupervisorResult")
      .def_property_readonly("qdot", [](const SupervisorResult& r) {
        py::array_t<double> a(N);
        for (int i = 0; i < N; ++i) a.mutable_data()[i] = r.qdot[i];
        return a;
      })
      .def_readonly("fault", &SupervisorResult::fault)
      .def_readonly("stopped", &SupervisorResult::stopped)
      .def_readonly("reasons", &SupervisorResult::reasons)
      .def_readonly("force_bound", &SupervisorResult::force_bound)
      .def_readonly("feed_bound", &SupervisorResult::feed_bound);

  py::class_<Supervisor>(m, "Supervisor")
      .def(py::init<JointLimits, SupervisorParams>())
      .def("reset", &Supervisor::reset)
      .def_readonly("force_latched", &Supervisor::force_latched)
      .def_readonly("last_force_bound", &Supervisor::last_force_bound)
      .def_property_readonly("prev", [](py::object self) {   // a view: writing it sets the previous command
        Supervisor& s = self.cast<Supervisor&>();
        return py::array_t<double>({static_cast<py::ssize_t>(N)}, {static_cast<py::ssize_t>(sizeof(double))},
                                   s.prev.data(), self);
      })
      .def("check", &check_py, py::arg("t"), py::arg("qdot"), py::arg("q"), py::arg("js_stamp"), py::arg("cmd_stamp"),
           py::arg("mode"), py::arg("dt"), py::arg("obs_stamp") = py::none(), py::arg("force") = py::none(),
           py::arg("force_cov") = py::none(), py::arg("force_stamp") = py::none(), py::arg("force_valid") = false,
           py::arg("J") = py::none(), py::arg("tip") = py::none(), py::arg("conditioning") = py::none(),
           py::arg("ramp") = true, py::arg("known_force_stamp") = py::none(), py::arg("known_force_contact") = false,
           py::arg("feed_load") = py::none(), py::arg("feed_std") = 0.0, py::arg("feed_margin") = 0.0,
           py::arg("force_zero_band") = false);

  py::class_<FeedForceParams>(m, "FeedForceParams")
      .def(py::init([](double mass, double damping, double std, double max_gap, double latency, double window) {
             return FeedForceParams{mass, damping, std, max_gap, latency, window};
           }),
           py::arg("mass"), py::arg("damping"), py::arg("std"), py::arg("max_gap"), py::arg("latency"),
           py::arg("rate_window"))
      .def_readonly("mass", &FeedForceParams::mass)
      .def_readonly("damping", &FeedForceParams::damping)
      .def_readonly("std", &FeedForceParams::std)
      .def_readonly("max_gap", &FeedForceParams::max_gap)
      .def_readonly("latency", &FeedForceParams::latency)
      .def_readonly("rate_window", &FeedForceParams::rate_window);
  py::class_<FeedForceObserver>(m, "FeedForceObserver")
      .def(py::init<FeedForceParams>(), py::arg("params"))
      .def("reset", &FeedForceObserver::reset)
      .def("update", &FeedForceObserver::update, py::arg("stamp"), py::arg("velocity"), py::arg("effort"))
      .def_readonly("valid", &FeedForceObserver::valid)
      .def_readonly("load", &FeedForceObserver::load)
      .def_readonly("stamp", &FeedForceObserver::stamp)
      .def_readonly("rate", &FeedForceObserver::rate)
      .def("stop_margin", &FeedForceObserver::stop_margin, py::arg("velocity"), py::arg("max_acceleration"))
      .def("rest_bound", &FeedForceObserver::rest_bound, py::arg("z"));

  py::class_<ReliefParams>(m, "ReliefParams")
      .def(py::init([](double k, double tau, double vmax, double age, double band) {
             return ReliefParams{k, tau, vmax, age, band};
           }),
           py::arg("stiffness"), py::arg("time_constant"), py::arg("max_speed"), py::arg("max_age"), py::arg("band"));
  m.def("contact_relief", [](py::handle force, py::handle cov, double axis_angle, double z, const ReliefParams& rp) {
    auto [F, S] = force_and_covariance(force, cov, "contact_relief");
    return lst(contact_relief(F, S, axis_angle, z, rp));
  }, py::arg("force"), py::arg("covariance"), py::arg("axis_angle"), py::arg("z"), py::arg("params"));
  m.def("force_upper_bound", [](py::handle force, py::handle cov, double z) {
    auto [F, S] = force_and_covariance(force, cov, "force_upper_bound");
    return force_upper_bound(F[0], F[1], S, z);
  }, py::arg("force"), py::arg("covariance"), py::arg("z") = 1.645);

  py::class_<ModeMachine>(m, "ModeMachine")
      .def(py::init<double, double>(), py::arg("parallel_tolerance"), py::arg("observation_max_age"))
      .def_readonly("parallel_tolerance", &ModeMachine::parallel_tolerance)
      .def_readonly("observation_max_age", &ModeMachine::observation_max_age)
      .def_readonly("mode", &ModeMachine::mode)
      .def_readonly("fault_reason", &ModeMachine::fault_reason)
      .def_readonly("message", &ModeMachine::message)
      .def_readwrite("changed", &ModeMachine::changed)
      .def_property_readonly("vessel_direction",
                             [](const ModeMachine& mm) -> py::object {
                               if (!mm.vessel_direction) return py::none();
                               py::array_t<double> a(3);
                               for (int i = 0; i < 3; ++i) a.mutable_data()[i] = (*mm.vessel_direction)[i];
                               return a;
                             })
      .def("fault", &ModeMachine::fault)
      .def("request", [](ModeMachine& mm, int mode, py::handle dir, py::handle ctx) {
        return mm.request(mode, opt_v3(dir), context_from(ctx));
      }, py::arg("mode"), py::arg("vessel_direction") = py::none(), py::arg("context") = py::none());

  py::class_<CoreParams>(m, "CoreParams")
      .def(py::init([](py::kwargs kw) {
        CoreParams p;
        p.period = kw["period"].cast<double>();
        p.estimator_gain = kw["estimator_gain"].cast<double>();
        p.estimator_history = kw["estimator_history"].cast<double>();
        p.correction = kw["correction"].cast<CorrectionGains>();
        p.correction_enabled = kw["correction_enabled"].cast<bool>();
        py::object fo = kw["free_orient"];
        p.has_free_orient = !fo.is_none();
        if (p.has_free_orient) p.free_orient = fo.cast<FreeOrientGains>();
        p.contact_pivot = kw["contact_orient_correction"].cast<std::string>() == "pivot";
        p.contact_guided = kw["contact_advance"].cast<std::string>() == "guided";
        py::object cr = kw["contact_relief"];
        p.has_relief = !cr.is_none();
        if (p.has_relief) p.relief = cr.cast<ReliefParams>();
        p.orient_feed_gain = kw["contact_orient_feed_gain"].cast<double>();
        p.orient_feed_max_speed = kw["contact_orient_feed_max_speed"].cast<double>();
        p.tissue_clearance = kw["tissue_clearance"].cast<double>();
        p.advance_line_tolerance = kw["advance_line_tolerance"].cast<double>();
        p.advance_line_gain = kw["advance_line_gain"].cast<double>();
        p.advance_line_max_speed = kw["advance_line_max_speed"].cast<double>();
        p.advance_line_max_travel = kw["advance_line_max_travel"].cast<double>();
        py::object comp = kw["compensation"];
        p.has_compensation = !comp.is_none();
        if (p.has_compensation) p.compensation = mat<3, 3>(comp, "compensation");
        p.auto_orient_gain = kw["auto_orient_gain"].cast<double>();
        p.auto_orient_max_rate = kw["auto_orient_max_rate"].cast<double>();
        p.auto_orient_tolerance = kw["auto_orient_tolerance"].cast<double>();
        p.parallel_tolerance = kw["parallel_tolerance"].cast<double>();
        p.observation_max_age = kw["observation_max_age"].cast<double>();
        p.observation_moves_with_stage = kw["observation_moves_with_stage"].cast<bool>();
        p.supervisor = kw["supervisor"].cast<SupervisorParams>();
        p.backlash = kw["backlash"].cast<BacklashParams>();
        py::object ff = kw.contains("feed_force") ? py::object(kw["feed_force"]) : py::object(py::none());
        p.has_feed = !ff.is_none();
        if (p.has_feed) p.feed = ff.cast<FeedForceParams>();
        return p;
      }));

  py::class_<PreparedModel>(m, "PreparedModel")
      .def(py::init([](py::handle qt0, py::handle tip, double angle, py::handle Jt, py::handle at, py::handle J,
                       py::handle Minv, py::handle Sinv, py::handle cond_orient, py::handle cond_advance) {
             PreparedModel pm;
             pm.qt0 = floats<3>(qt0);
             pm.tip = floats<3>(tip);
             pm.angle = angle;
             pm.Jt = mat<3, 3>(Jt, "Jt");
             pm.at = floats<3>(at);
             pm.J = mat3x6(J);
             pm.has_Minv = !Minv.is_none();
             if (pm.has_Minv) pm.Minv = mat<4, 4>(Minv, "Minv");
             pm.has_Sinv = !Sinv.is_none();
             if (pm.has_Sinv) pm.Sinv = mat<3, 3>(Sinv, "Sinv");
             auto co = floats<2>(cond_orient), ca = floats<2>(cond_advance);
             pm.cond_orient_smin = co[0];
             pm.cond_orient = co[1];
             pm.cond_advance_smin = ca[0];
             pm.cond_advance = ca[1];
             return pm;
           }),
           py::arg("qt0"), py::arg("tip"), py::arg("angle"), py::arg("Jt"), py::arg("at"), py::arg("J"), py::arg("Minv"),
           py::arg("Sinv"), py::arg("cond_orient"), py::arg("cond_advance"))
      .def_property_readonly("qt0", [](const PreparedModel& p) { return lst(p.qt0); })
      .def("orient_rates", [](const PreparedModel& p, py::handle corr, double rate) {
        if (!p.has_Minv) throw py::value_error("mode_orient: singular orient matrix [J_s J_I; a_s a_I]");
        return lst(Core::mode_orient_rates(p, floats<3>(corr), rate));
      }, py::arg("correction"), py::arg("angle_rate"))
      .def("advance_stage", [](const PreparedModel& p, py::handle u, double feed, double stent, py::handle corr) {
        if (!p.has_Sinv) throw py::value_error("mode_advance: singular stage block J[:, 0:3]");
        return lst(Core::mode_advance_stage(p, floats<3>(u), feed, stent, floats<3>(corr)));
      }, py::arg("x_T"), py::arg("feed_rate"), py::arg("stent_rate"), py::arg("correction"));

  py::class_<Core>(m, "Core")
      .def(py::init<CoreParams, JointLimits>())
      .def("set_model", &Core::set_model)
      .def_property_readonly("has_model", &Core::has_model)
      .def("step", [](Core& c, double t, py::handle inputs, py::handle model_error) {
        CoreInputs in = inputs_from(inputs, model_error);
        auto [qdot, st] = c.step(t, in);
        py::array_t<double> a(N);
        for (int i = 0; i < N; ++i) a.mutable_data()[i] = qdot[i];
        return py::make_tuple(a, state_dict(st));
      }, py::arg("t"), py::arg("inputs"), py::arg("model_error") = py::none())
      .def("set_mode", [](Core& c, int mode, py::handle dir) { return c.set_mode(mode, opt_v3(dir)); })
      .def("context", [](const Core& c) { return context_dict(c.context()); })
      .def_readwrite("auto_orient", &Core::auto_orient)
      .def_property_readonly("machine", [](Core& c) -> ModeMachine& { return c.machine; },
                             py::return_value_policy::reference_internal)
      .def_property_readonly("supervisor", [](Core& c) -> Supervisor& { return c.supervisor; },
                             py::return_value_policy::reference_internal)
      .def_property_readonly("estimator", [](Core& c) -> TipEstimator& { return c.estimator; },
                             py::return_value_policy::reference_internal)
      .def_property_readonly("corrector", [](Core& c) -> TipCorrector& { return c.corrector; },
                             py::return_value_policy::reference_internal)
      .def_property_readonly("backlash", [](Core& c) -> BacklashModel& { return c.backlash; },
                             py::return_value_policy::reference_internal);

  // the tick's request book, for its unit test: record(id, accepted, message), due(id), answer(write) with
  // write(id, accepted, message) -> bool (False: the slot was busy)
  py::class_<RequestLedger>(m, "RequestLedger")
      .def(py::init<>())
      .def("due", &RequestLedger::due)
      .def("record", [](RequestLedger& l, uint64_t id, bool ok, const std::string& msg) { l.record({id, ok, msg}); })
      .def("answer", [](RequestLedger& l, py::function write) {
        l.answer([&write](const ModeAnswer& a) { return write(a.id, a.accepted, a.message).cast<bool>(); });
      })
      .def_readonly("executed", &RequestLedger::executed)
      .def_readonly("answered", &RequestLedger::answered);

  py::class_<ControllerRt::Settings>(m, "RtSettings")
      .def(py::init<>())
      .def_readwrite("period", &ControllerRt::Settings::period)
      .def_readwrite("joint_state_timeout", &ControllerRt::Settings::joint_state_timeout)
      .def_readwrite("command_timeout", &ControllerRt::Settings::command_timeout)
      .def_readwrite("max_input_age", &ControllerRt::Settings::max_input_age)
      .def_readwrite("max_future", &ControllerRt::Settings::max_future)
      .def_readwrite("priority", &ControllerRt::Settings::priority)
      .def_readwrite("io_priority", &ControllerRt::Settings::io_priority);

  py::class_<ControllerRt>(m, "ControllerRt")
      .def(py::init<CoreParams, JointLimits, std::vector<std::string>, ControllerRt::Settings>())
      .def("start", &ControllerRt::start, py::arg("context"), py::arg("clock"), py::arg("measured_js"),
           py::arg("command"),
           py::arg("estop"), py::arg("force"), py::arg("measured_cf"), py::arg("servo_jv"),
           py::arg("taps") = std::map<std::string, std::pair<std::string, std::string>>{}, py::arg("manual") = false,
           py::call_guard<py::gil_scoped_release>())
      .def("stop", &ControllerRt::stop, py::call_guard<py::gil_scoped_release>())
      .def("tick_once", [](ControllerRt& r) {
        V6 q;
        {
          py::gil_scoped_release nogil;
          q = r.tick_once();
        }
        return lst(q);
      })
      .def("set_model", &ControllerRt::set_model, py::call_guard<py::gil_scoped_release>())
      .def("set_observation", [](ControllerRt& r, py::handle tip, double angle, double stamp, bool valid,
                                 double exit_angle, py::handle exit) {
        ObservationIn o;
        o.present = true;
        o.valid = valid;
        o.tip = floats<3>(tip);
        o.tip_angle = angle;
        o.stamp = stamp;
        o.exit_angle = exit_angle;
        o.exit = opt_v3(exit).value_or(kNaN3);
        py::gil_scoped_release nogil;
        r.set_observation(o);
      }, py::arg("tip"), py::arg("tip_angle"), py::arg("stamp"), py::arg("valid"), py::arg("exit_angle") = NAN,
         py::arg("exit") = py::none())
      .def("set_mode", [](ControllerRt& r, int mode, py::handle dir, double timeout) {
        auto d = opt_v3(dir);
        py::gil_scoped_release nogil;
        return r.request(0, mode, d, timeout);
      }, py::arg("mode"), py::arg("vessel_direction"), py::arg("timeout") = 0.25)
      .def("toggle_auto_orient", [](ControllerRt& r, double timeout) {
        py::gil_scoped_release nogil;
        return r.request(1, 0, std::nullopt, timeout);
      }, py::arg("timeout") = 0.25)
      .def("snapshot", [](ControllerRt& r) -> py::object {
        TickSnapshot s;
        {
          py::gil_scoped_release nogil;
          s = r.snapshot();
        }
        if (s.ticks == 0) return py::none();
        py::dict d = state_dict(s.state);
        d["qdot"] = lst(s.qdot);
        d["joints"] = s.has_joints ? py::object(lst(s.joints.q)) : py::object(py::none());
        d["joints_stamp"] = s.has_joints ? s.joints.stamp : -kInf;
        d["vessel_direction"] = s.vessel_direction ? py::object(lst(*s.vessel_direction)) : py::object(py::none());
        d["context"] = context_dict(s.context);
        d["ticks"] = s.ticks;
        d["t"] = s.t;
        d["estop"] = s.estop;
        d["known_force"] = s.known_force;
        return d;
      })
      .def("observation_latencies", &ControllerRt::observation_latencies)
      .def("force_latencies", &ControllerRt::force_latencies)
      .def("force_arrivals", [](ControllerRt& r) {
        py::gil_scoped_release nogil;
        return r.force_arrivals();
      })
      .def("loop_stats", [](ControllerRt& r, double w) { return ctr_rt_py::loop_stats(r.loop(), w); },
           py::arg("window_s") = 1.0)
      .def("drop_counts", [](ControllerRt& r) { return ctr_rt_py::drop_counts(r.drops()); })
      .def("publisher_stats", [](ControllerRt& r) { return ctr_rt_py::publisher_stats(r.publisher()); });

  ctr_rt_py::bind_reference_loop(m);
}
