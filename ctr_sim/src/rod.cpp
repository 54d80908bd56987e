// ctr_sim._rod: the static equilibrium of the discretised planar Kirchhoff rod (ctr_sim.rod documents the model and
// is the entry point; this is its only implementation).
//
// The simulator's independent world updates at 100 Hz; in Python (numpy per load term, ~20 energy evaluations per
// update) one update took 3-17 ms on this machine kind, most of a core at 100 Hz.  Here one Newton solve is a few
// microseconds per iteration.
//
// Unknowns: the N segment angles phi [rad].  Nodes x_0 = base, x_{k+1} = x_k + h_k (cos phi_k, sin phi_k) [m].
// Energy [J]: sum_k EI_k / (2 l_k) (phi_k - phi_{k-1} - kappa0_k l_k)^2 (phi_{-1} = base angle, l_0 = h_0 / 2,
// l_k = (h_{k-1} + h_k) / 2) plus the loads, each a potential of the node positions:
//   force     constant nodal forces f_k [N]: -f_k . x_k
//   box       node i, origin o, unit axis a, bounds [lo, hi] [m], stiffness k [N/m]: k/2 viol^2, viol the
//             excess of (x_i - o) . a beyond the bounds (NaN bound: none)
//   annulus   node i within radius r +- half of a centre c [m]: k/2 viol^2
//   friction  node i, anchor p, unit tangent t, limit L = mu N [N], stiffness k: with d = (x_i - p) . t,
//             k d^2 / 2 for |d| <= L / k, else L (|d| - L / (2 k)) (elastic-plastic Coulomb, C1)
//   viscous   node i, previous position p, unit axis a, coefficient c [N/m]: c/2 ((x_i - p) . a)^2
//   pin       the point (1 - w) x_j + w x_{j+1} held at H: k/2 |p - H|^2 (j < 0: none)
// Newton on phi: H = bending + J^T Hx J + diag(-h_j t_j . G_{>j}), with node-local blocks summed from the tip
// (S_m = sum_{k >= m} Hx_k, entry (i, j) = h_i h_j n_i^T S_{max(i,j)+1} n_j) and the pin's rank-2 term; Cholesky
// with Levenberg damping where H is not positive definite; backtracking line search on the energy.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

namespace py = pybind11;

namespace {

using Arr = py::array_t<double, py::array::c_style | py::array::forcecast>;
using IArr = py::array_t<long long, py::array::c_style | py::array::forcecast>;

struct V2 {
  double x = 0.0, y = 0.0;
};
struct M2 {
  double xx = 0.0, xy = 0.0, yy = 0.0;  // symmetric 2 x 2
};

struct Rows {  // one kind of node-local load
  std::vector<long long> node;
  std::vector<double> a, b, c, d, e, f, g;  // meaning per kind (see load())
};

struct Problem {
  int n = 0;
  V2 base;
  double base_angle = 0.0;
  std::vector<double> h, EI, kappa0, lv;
  std::vector<V2> force;
  Rows box, annulus, friction, viscous;
  long long pin_j = -1;
  double pin_w = 0.0, pin_k = 0.0;
  V2 pin_hole;
};

struct Eval {
  double energy = 0.0;
  std::vector<double> grad;  // dE/dphi
  std::vector<double> hess;  // row-major n x n
  std::vector<V2> x, t;      // nodes, segment tangents
  std::vector<V2> g;         // dV/dx per node (loads only)
  std::vector<M2> hx;        // node-local Hessian blocks
};

void add_box(const Problem& p, std::vector<V2>& x, Eval& ev, bool hessian, std::vector<V2>* per_row) {
  const Rows& r = p.box;
  for (size_t q = 0; q < r.node.size(); ++q) {
    const long long i = r.node[q];
    const double ax = r.c[q], ay = r.d[q], lo = r.e[q], hi = r.f[q], k = r.g[q];
    const double s = (x[i].x - r.a[q]) * ax + (x[i].y - r.b[q]) * ay;
    double viol = 0.0;
    if (!std::isnan(lo) && s < lo) viol = s - lo;
    if (!std::isnan(hi) && s > hi) viol = s - hi;
    if (per_row) (*per_row)[q] = V2{-k * viol * ax, -k * viol * ay};
    if (viol == 0.0) continue;
    ev.energy += 0.5 * k * viol * viol;
    ev.g[i].x += k * viol * ax;
    ev.g[i].y += k * viol * ay;
    if (hessian) {
      ev.hx[i].xx += k * ax * ax;
      ev.hx[i].xy += k * ax * ay;
      ev.hx[i].yy += k * ay * ay;
    }
  }
}

void add_annulus(const Problem& p, std::vector<V2>& x, Eval& ev, bool hessian, std::vector<V2>* per_row) {
  const Rows& r = p.annulus;  // a, b centre; c radius; d half width; e stiffness
  for (size_t q = 0; q < r.node.size(); ++q) {
    const long long i = r.node[q];
    const double dx = x[i].x - r.a[q], dy = x[i].y - r.b[q], k = r.e[q];
    const double rho = std::hypot(dx, dy), e = rho - r.c[q];
    const double pen = std::copysign(std::max(std::fabs(e) - r.d[q], 0.0), e);
    if (per_row) (*per_row)[q] = V2{0.0, 0.0};
    if (pen == 0.0 || rho == 0.0) continue;
    const double ux = dx / rho, uy = dy / rho;
    ev.energy += 0.5 * k * pen * pen;
    ev.g[i].x += k * pen * ux;
    ev.g[i].y += k * pen * uy;
    if (per_row) (*per_row)[q] = V2{-k * pen * ux, -k * pen * uy};
    if (hessian) {
      const double c = pen / rho;
      ev.hx[i].xx += k * (ux * ux + c * (1.0 - ux * ux));
      ev.hx[i].xy += k * (ux * uy - c * ux * uy);
      ev.hx[i].yy += k * (uy * uy + c * (1.0 - uy * uy));
    }
  }
}

void add_friction(const Problem& p, std::vector<V2>& x, Eval& ev, bool hessian, std::vector<V2>* per_row) {
  const Rows& r = p.friction;  // a, b anchor; c, d tangent; e limit [N]; f stiffness
  for (size_t q = 0; q < r.node.size(); ++q) {
    const long long i = r.node[q];
    const double tx = r.c[q], ty = r.d[q], lim = r.e[q], k = r.f[q];
    const double d = (x[i].x - r.a[q]) * tx + (x[i].y - r.b[q]) * ty;
    const double delta = lim / k;
    double force;
    if (std::fabs(d) <= delta) {
      ev.energy += 0.5 * k * d * d;
      force = k * d;
      if (hessian) {
        ev.hx[i].xx += k * tx * tx;
        ev.hx[i].xy += k * tx * ty;
        ev.hx[i].yy += k * ty * ty;
      }
    } else {
      ev.energy += lim * (std::fabs(d) - 0.5 * delta);
      force = std::copysign(lim, d);
    }
    ev.g[i].x += force * tx;
    ev.g[i].y += force * ty;
    if (per_row) (*per_row)[q] = V2{-force * tx, -force * ty};
  }
}

void add_viscous(const Problem& p, std::vector<V2>& x, Eval& ev, bool hessian, std::vector<V2>* per_row) {
  const Rows& r = p.viscous;  // a, b previous; c, d axis; e coefficient
  for (size_t q = 0; q < r.node.size(); ++q) {
    const long long i = r.node[q];
    const double ax = r.c[q], ay = r.d[q], c = r.e[q];
    const double d = (x[i].x - r.a[q]) * ax + (x[i].y - r.b[q]) * ay;
    ev.energy += 0.5 * c * d * d;
    ev.g[i].x += c * d * ax;
    ev.g[i].y += c * d * ay;
    if (per_row) (*per_row)[q] = V2{-c * d * ax, -c * d * ay};
    if (hessian) {
      ev.hx[i].xx += c * ax * ax;
      ev.hx[i].xy += c * ax * ay;
      ev.hx[i].yy += c * ay * ay;
    }
  }
}

// Energy, gradient and (optionally) Hessian at phi; per-row forces on the rod when asked.
void evaluate(const Problem& p, const std::vector<double>& phi, Eval& ev, bool hessian,
              std::vector<std::vector<V2>>* rows = nullptr, V2* pin_force = nullptr) {
  const int n = p.n;
  ev.x.assign(n + 1, V2{});
  ev.t.assign(n, V2{});
  ev.g.assign(n + 1, V2{});
  ev.hx.assign(n + 1, M2{});
  ev.grad.assign(n, 0.0);
  ev.energy = 0.0;
  ev.x[0] = p.base;
  for (int k = 0; k < n; ++k) {
    ev.t[k] = V2{std::cos(phi[k]), std::sin(phi[k])};
    ev.x[k + 1] = V2{ev.x[k].x + p.h[k] * ev.t[k].x, ev.x[k].y + p.h[k] * ev.t[k].y};
  }
  std::vector<double> m(n);
  for (int k = 0; k < n; ++k) {
    const double prev = k ? phi[k - 1] : p.base_angle;
    const double ks = p.EI[k] / p.lv[k];
    const double d = phi[k] - prev - p.kappa0[k] * p.lv[k];
    ev.energy += 0.5 * ks * d * d;
    m[k] = ks * d;
  }
  for (int k = 0; k < n; ++k) ev.grad[k] = m[k] - (k + 1 < n ? m[k + 1] : 0.0);
  for (int k = 0; k <= n; ++k) {
    ev.energy -= p.force[k].x * ev.x[k].x + p.force[k].y * ev.x[k].y;
    ev.g[k].x -= p.force[k].x;
    ev.g[k].y -= p.force[k].y;
  }
  add_box(p, ev.x, ev, hessian, rows ? &(*rows)[0] : nullptr);
  add_annulus(p, ev.x, ev, hessian, rows ? &(*rows)[1] : nullptr);
  add_friction(p, ev.x, ev, hessian, rows ? &(*rows)[2] : nullptr);
  add_viscous(p, ev.x, ev, hessian, rows ? &(*rows)[3] : nullptr);
  V2 pin_e;
  const bool pin = p.pin_j >= 0;
  if (pin) {
    const long long j = p.pin_j;
    const double w = p.pin_w, k = p.pin_k;
    pin_e = V2{(1.0 - w) * ev.x[j].x + w * ev.x[j + 1].x - p.pin_hole.x,
               (1.0 - w) * ev.x[j].y + w * ev.x[j + 1].y - p.pin_hole.y};
    ev.energy += 0.5 * k * (pin_e.x * pin_e.x + pin_e.y * pin_e.y);
    ev.g[j].x += (1.0 - w) * k * pin_e.x;
    ev.g[j].y += (1.0 - w) * k * pin_e.y;
    ev.g[j + 1].x += w * k * pin_e.x;
    ev.g[j + 1].y += w * k * pin_e.y;
    if (pin_force) *pin_force = V2{-k * pin_e.x, -k * pin_e.y};
  }
  // suffix sums from the tip: G_{>j} and S_{>j}
  std::vector<V2> tail(n + 1);
  std::vector<M2> stail(n + 1);
  V2 acc;
  M2 sacc;
  for (int k = n; k >= 1; --k) {
    acc.x += ev.g[k].x;
    acc.y += ev.g[k].y;
    sacc.xx += ev.hx[k].xx;
    sacc.xy += ev.hx[k].xy;
    sacc.yy += ev.hx[k].yy;
    tail[k] = acc;
    stail[k] = sacc;
  }
  std::vector<V2> nrm(n);
  for (int j = 0; j < n; ++j) {
    nrm[j] = V2{-p.h[j] * ev.t[j].y, p.h[j] * ev.t[j].x};
    ev.grad[j] += nrm[j].x * tail[j + 1].x + nrm[j].y * tail[j + 1].y;
  }
  if (!hessian) return;
  ev.hess.assign(static_cast<size_t>(n) * n, 0.0);
  for (int k = 0; k < n; ++k) {
    const double ks = p.EI[k] / p.lv[k];
    ev.hess[k * n + k] += ks;
    if (k + 1 < n) {
      const double ks1 = p.EI[k + 1] / p.lv[k + 1];
      ev.hess[k * n + k] += ks1;
      ev.hess[k * n + k + 1] -= ks1;
      ev.hess[(k + 1) * n + k] -= ks1;
    }
  }
  for (int i = 0; i < n; ++i) {
    for (int j = i; j < n; ++j) {
      const M2& s = stail[j + 1];  // max(i, j) + 1 = j + 1
      const double sx = s.xx * nrm[j].x + s.xy * nrm[j].y, sy = s.xy * nrm[j].x + s.yy * nrm[j].y;
      const double v = nrm[i].x * sx + nrm[i].y * sy;
      ev.hess[i * n + j] += v;
      if (j != i) ev.hess[j * n + i] += v;
    }
    ev.hess[i * n + i] -= p.h[i] * (ev.t[i].x * tail[i + 1].x + ev.t[i].y * tail[i + 1].y);
  }
  if (pin) {
    const long long pj = p.pin_j;
    std::vector<V2> v(n);
    for (int q = 0; q < n; ++q) {
      const double a = q < pj ? 1.0 : (q == pj ? p.pin_w : 0.0);
      v[q] = V2{a * nrm[q].x, a * nrm[q].y};
    }
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) ev.hess[i * n + j] += p.pin_k * (v[i].x * v[j].x + v[i].y * v[j].y);
  }
}

// Cholesky of a (n x n, row-major) + mu I in place of l; false when not positive definite.
bool cholesky(const std::vector<double>& a, double mu, int n, std::vector<double>& l) {
  l.assign(static_cast<size_t>(n) * n, 0.0);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j <= i; ++j) {
      double s = a[i * n + j] + (i == j ? mu : 0.0);
      for (int k = 0; k < j; ++k) s -= l[i * n + k] * l[j * n + k];
      if (i == j) {
        if (!(s > 0.0)) return false;
        l[i * n + i] = std::sqrt(s);
      } else {
        l[i * n + j] = s / l[j * n + j];
      }
    }
  }
  return true;
}

std::vector<double> newton_step(const Eval& ev, int n, double scale) {
  std::vector<double> l;
  double mu = 0.0;
  while (!cholesky(ev.hess, mu, n, l)) {
    mu = std::max(mu * 10.0, 1e-9 * scale);
    if (mu > 1e6 * scale) throw std::runtime_error("solve_rod: the Hessian cannot be made positive definite");
  }
  std::vector<double> y(n), s(n);
  for (int i = 0; i < n; ++i) {
    double v = ev.grad[i];
    for (int k = 0; k < i; ++k) v -= l[i * n + k] * y[k];
    y[i] = v / l[i * n + i];
  }
  for (int i = n - 1; i >= 0; --i) {
    double v = y[i];
    for (int k = i + 1; k < n; ++k) v -= l[k * n + i] * s[k];
    s[i] = v / l[i * n + i];
  }
  return s;
}

Rows load_rows(const IArr& node, const Arr& data, int cols, int n_nodes, const char* what) {
  Rows r;
  if (node.ndim() != 1 || data.ndim() != 2 || data.shape(0) != node.shape(0) || data.shape(1) != cols)
    throw std::invalid_argument(std::string("solve_rod: ") + what + " rows must be (M,) nodes and (M, " +
                                std::to_string(cols) + ") data");
  const auto nd = node.unchecked<1>();
  const auto dd = data.unchecked<2>();
  std::vector<double>* colv[7] = {&r.a, &r.b, &r.c, &r.d, &r.e, &r.f, &r.g};
  for (py::ssize_t q = 0; q < node.shape(0); ++q) {
    if (nd(q) < 1 || nd(q) >= n_nodes)
      throw std::invalid_argument(std::string("solve_rod: ") + what + " node index out of range (1..N)");
    r.node.push_back(nd(q));
    for (int c = 0; c < cols; ++c) colv[c]->push_back(dd(q, c));
  }
  return r;
}

Problem make_problem(const Arr& base, double base_angle, const Arr& h, const Arr& EI, const Arr& kappa0,
                     py::ssize_t n_phi, const Arr& force, const IArr& box_node, const Arr& box, const IArr& ann_node,
                     const Arr& ann, const IArr& fr_node, const Arr& fr, const IArr& vis_node, const Arr& vis,
                     long long pin_j, double pin_w, const Arr& pin_hole, double pin_k) {
  Problem p;
  p.n = static_cast<int>(h.size());
  const int n = p.n;
  if (n < 1 || EI.size() != n || kappa0.size() != n || n_phi != n || base.size() != 2 || force.ndim() != 2 ||
      force.shape(0) != n + 1 || force.shape(1) != 2 || pin_hole.size() != 2)
    throw std::invalid_argument("solve_rod: h, EI, kappa0, phi must be (N,), force (N+1, 2), base and hole (2,)");
  p.base = V2{base.data()[0], base.data()[1]};
  p.base_angle = base_angle;
  p.h.assign(h.data(), h.data() + n);
  p.EI.assign(EI.data(), EI.data() + n);
  p.kappa0.assign(kappa0.data(), kappa0.data() + n);
  p.lv.resize(n);
  for (int k = 0; k < n; ++k) p.lv[k] = k ? 0.5 * (p.h[k - 1] + p.h[k]) : 0.5 * p.h[0];
  const auto fd = force.unchecked<2>();
  for (int k = 0; k <= n; ++k) p.force.push_back(V2{fd(k, 0), fd(k, 1)});
  p.box = load_rows(box_node, box, 7, n + 1, "box");
  p.annulus = load_rows(ann_node, ann, 5, n + 1, "annulus");
  p.friction = load_rows(fr_node, fr, 6, n + 1, "friction");
  p.viscous = load_rows(vis_node, vis, 5, n + 1, "viscous");
  if (pin_j >= n || (pin_j >= 0 && !(pin_w >= 0.0 && pin_w <= 1.0)))
    throw std::invalid_argument("solve_rod: pin segment out of range or weight outside [0, 1]");
  p.pin_j = pin_j;
  p.pin_w = pin_w;
  p.pin_k = pin_k;
  p.pin_hole = V2{pin_hole.data()[0], pin_hole.data()[1]};
  return p;
}

Arr to_arr(const std::vector<V2>& v) {
  Arr out({static_cast<py::ssize_t>(v.size()), static_cast<py::ssize_t>(2)});
  auto o = out.mutable_unchecked<2>();
  for (size_t q = 0; q < v.size(); ++q) {
    o(q, 0) = v[q].x;
    o(q, 1) = v[q].y;
  }
  return out;
}

// Newton from phi0 (module comment): (phi, nodes, per-row forces on the rod of box, annulus, friction, viscous,
// the pin's force (1, 2), energy, iterations, max |dE/dphi|).
py::tuple solve(const Arr& base, double base_angle, const Arr& h, const Arr& EI, const Arr& kappa0, const Arr& phi0,
                const Arr& force, const IArr& box_node, const Arr& box, const IArr& ann_node, const Arr& ann,
                const IArr& fr_node, const Arr& fr, const IArr& vis_node, const Arr& vis, long long pin_j,
                double pin_w, const Arr& pin_hole, double pin_k, double tol, int max_iter) {
  const Problem p = make_problem(base, base_angle, h, EI, kappa0, phi0.size(), force, box_node, box, ann_node, ann,
                                 fr_node, fr, vis_node, vis, pin_j, pin_w, pin_hole, pin_k);
  const int n = p.n;
  double scale = 0.0;
  for (int k = 0; k < n; ++k) scale = std::max(scale, p.EI[k] / p.lv[k]);
  std::vector<double> phi(phi0.data(), phi0.data() + n);
  Eval ev, trial;
  int it = 0;
  double last = std::numeric_limits<double>::infinity();
  {
    py::gil_scoped_release release;
    for (it = 1; it <= max_iter; ++it) {
      evaluate(p, phi, ev, true);
      const std::vector<double> step = newton_step(ev, n, scale);
      double slope = 0.0, big = 0.0;
      for (int k = 0; k < n; ++k) {
        slope += ev.grad[k] * step[k];
        big = std::max(big, std::fabs(step[k]));
      }
      double alpha = 1.0;
      std::vector<double> cand(n);
      while (true) {
        for (int k = 0; k < n; ++k) cand[k] = phi[k] - alpha * step[k];
        evaluate(p, cand, trial, false);
        if (trial.energy <= ev.energy - 1e-4 * alpha * slope || trial.energy <= ev.energy || alpha < 1e-8) break;
        alpha *= 0.5;
      }
      if (!std::isfinite(trial.energy)) throw std::runtime_error("solve_rod: the energy is not finite");
      phi = cand;
      last = alpha * big;
      if (last < tol) break;
    }
  }
  if (it > max_iter)
    throw std::runtime_error("solve_rod: no equilibrium within " + std::to_string(max_iter) +
                             " Newton steps (last step " + std::to_string(last) + " rad)");
  std::vector<std::vector<V2>> rows = {std::vector<V2>(p.box.node.size()), std::vector<V2>(p.annulus.node.size()),
                                       std::vector<V2>(p.friction.node.size()),
                                       std::vector<V2>(p.viscous.node.size())};
  V2 pin_force;
  evaluate(p, phi, ev, false, &rows, &pin_force);
  Arr phi_out(n);
  std::copy(phi.begin(), phi.end(), phi_out.mutable_data());
  double gmax = 0.0;
  for (double g : ev.grad) gmax = std::max(gmax, std::fabs(g));
  return py::make_tuple(phi_out, to_arr(ev.x), to_arr(rows[0]), to_arr(rows[1]), to_arr(rows[2]), to_arr(rows[3]),
                        to_arr(std::vector<V2>{pin_force}), ev.energy, it, gmax);
}

// The same problem evaluated at phi: (energy [J], dE/dphi (N,) [N m], d2E/dphi2 (N, N) [N m]), for the tests'
// finite differences.
py::tuple energy(const Arr& base, double base_angle, const Arr& h, const Arr& EI, const Arr& kappa0, const Arr& phi,
                 const Arr& force, const IArr& box_node, const Arr& box, const IArr& ann_node, const Arr& ann,
                 const IArr& fr_node, const Arr& fr, const IArr& vis_node, const Arr& vis, long long pin_j,
                 double pin_w, const Arr& pin_hole, double pin_k) {
  const Problem p = make_problem(base, base_angle, h, EI, kappa0, phi.size(), force, box_node, box, ann_node, ann,
                                 fr_node, fr, vis_node, vis, pin_j, pin_w, pin_hole, pin_k);
  const int n = p.n;
  Eval ev;
  evaluate(p, std::vector<double>(phi.data(), phi.data() + n), ev, true);
  Arr g(n), hh({n, n});
  std::copy(ev.grad.begin(), ev.grad.end(), g.mutable_data());
  std::copy(ev.hess.begin(), ev.hess.end(), hh.mutable_data());
  return py::make_tuple(ev.energy, g, hh);
}

}  // namespace

PYBIND11_MODULE(_rod, m) {
  m.doc() = "Static equilibrium of the discretised planar Kirchhoff rod (ctr_sim.rod is the entry point).";
  m.def("solve", &solve);
  m.def("energy", &energy);
}
