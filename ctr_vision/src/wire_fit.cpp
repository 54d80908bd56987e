// ctr_vision._wire_fit: the Gauss-Newton fit of the exact tip-loaded cantilever to an observed centreline.
//
// ctr_vision.segment._elastica_fit is the documented entry point (model, parameters, return value); this is its
// only implementation.  Vision runs it about ten times a frame in ORIENT and ADVANCE (the kinked fit's trials),
// where in numpy it took half of the frame's time on the path from image to observation; here one fit takes
// tens of microseconds, with the GIL released.
//
// Pixel frame throughout [px, rad].  The model (seed 000 Appendix, eq. A1 with only a tip force F; Howell's
// elastica): EI theta'(s) is linear in the moment arm B - r(s), so with the arms taken from the observed points
// theta(s) = theta0 + alpha I_t(s) + beta I_n(s), I_t and I_n the arms along and across the A-B chord integrated
// along s (trapezoids on the knots and their mid-points), and r(s) = r0 + int_0^s (cos theta, sin theta) ds
// (Simpson-like quarter weights h/4 (y0 + 2 y_mid + y1) on each knot interval).  Parameters p = (r0 [2], theta0,
// alpha, beta); alpha and beta are scaled by max(s_tip, 1)^2.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <limits>
#include <optional>
#include <stdexcept>
#include <vector>

namespace py = pybind11;

namespace {

using cd = std::complex<double>;

struct V2 {
  double u = 0.0, v = 0.0;
};

V2 unit(double u, double v) {
  const double n = std::max(std::hypot(u, v), 1e-12);
  return {u / n, v / n};
}

struct FitResult {
  V2 a;
  double theta_a = 0.0, theta_b = 0.0;
  std::array<double, 5> p{};
  double rms = 0.0;
};

// Solve the k x k system M x = b in place by Gaussian elimination with partial pivoting; false when a pivot
// falls below 100 eps (the matrix is column-scaled to a unit diagonal, so that means singular).
bool solve_lu(std::array<std::array<double, 5>, 5>& M, std::array<double, 5>& b, int k) {
  const double eps = 100.0 * std::numeric_limits<double>::epsilon();
  for (int c = 0; c < k; ++c) {
    int piv = c;
    for (int r = c + 1; r < k; ++r)
      if (std::abs(M[r][c]) > std::abs(M[piv][c])) piv = r;
    if (!(std::abs(M[piv][c]) >= eps)) return false;
    if (piv != c) {
      std::swap(M[piv], M[c]);
      std::swap(b[piv], b[c]);
    }
    for (int r = c + 1; r < k; ++r) {
      const double f = M[r][c] / M[c][c];
      for (int j = c; j < k; ++j) M[r][j] -= f * M[c][j];
      b[r] -= f * b[c];
    }
  }
  for (int c = k - 1; c >= 0; --c) {
    double s = b[c];
    for (int j = c + 1; j < k; ++j) s -= M[c][j] * b[j];
    b[c] = s / M[c][c];
  }
  return true;
}

std::optional<FitResult> elastica_fit(const std::vector<V2>& obs, V2 face_point, V2 face_dir, double theta_init,
                                      V2 tip, double tip_theta_init, int iters, bool axial) {
  const size_t K = obs.size();
  if (K < 4) return std::nullopt;
  const V2& o3 = obs[std::min<size_t>(3, K - 1)];
  const V2 t_first = unit(o3.u - obs[0].u, o3.v - obs[0].v);
  const V2 nf{-face_dir.v, face_dir.u};
  const double tn = t_first.u * nf.u + t_first.v * nf.v;
  if (std::abs(tn) < 0.5) return std::nullopt;  // the wire must leave the face at less than 60 deg from its normal
  const double s0 = std::max(((obs[0].u - face_point.u) * nf.u + (obs[0].v - face_point.v) * nf.v) / tn, 0.0);
  const V2 a0{obs[0].u - s0 * t_first.u, obs[0].v - s0 * t_first.v};

  // knots: 0 (a0), the observations, the tip B; arms_k the points there
  const size_t nk = K + 2, m = K + 1, G = 2 * nk - 1;
  std::vector<double> knots(nk);
  std::vector<V2> arms_k(nk);
  knots[0] = 0.0;
  arms_k[0] = a0;
  double s = s0;
  for (size_t i = 0; i < K; ++i) {
    if (i > 0) s += std::hypot(obs[i].u - obs[i - 1].u, obs[i].v - obs[i - 1].v);
    knots[i + 1] = s;
    arms_k[i + 1] = obs[i];
  }
  knots[nk - 1] = s + std::hypot(tip.u - obs[K - 1].u, tip.v - obs[K - 1].v);
  arms_k[nk - 1] = tip;
  const double s_tip = knots[nk - 1];

  // the integration grid: the knots and their mid-points (the arms are linear in between)
  std::vector<double> grid(G);
  std::vector<V2> arms(G);
  for (size_t i = 0; i < nk; ++i) {
    grid[2 * i] = knots[i];
    arms[2 * i] = arms_k[i];
    if (i + 1 < nk) {
      grid[2 * i + 1] = 0.5 * (knots[i] + knots[i + 1]);
      arms[2 * i + 1] = {0.5 * (arms_k[i].u + arms_k[i + 1].u), 0.5 * (arms_k[i].v + arms_k[i + 1].v)};
    }
  }
  const V2 chord = unit(tip.u - a0.u, tip.v - a0.v);
  const double scale = std::pow(std::max(s_tip, 1.0), 2);
  // basis rows on the grid: 1, I_t / scale, I_n / scale (cumulative trapezoids of the arms along / across)
  std::vector<double> b1(G), b2(G);
  double it = 0.0, in = 0.0, pt = 0.0, pn = 0.0;
  for (size_t g = 0; g < G; ++g) {
    const double du = tip.u - arms[g].u, dv = tip.v - arms[g].v;
    const double yt = du * chord.u + dv * chord.v;   // the arm along the chord
    const double yn = -du * chord.v + dv * chord.u;  // ... and across it
    if (g > 0) {
      const double ds = grid[g] - grid[g - 1];
      it += 0.5 * (yt + pt) * ds;
      in += 0.5 * (yn + pn) * ds;
    }
    pt = yt;
    pn = yn;
    b1[g] = it / scale;
    b2[g] = in / scale;
  }

  std::array<double, 5> p{a0.u, a0.v, theta_init, 0.0, 0.0};
  if (std::isfinite(tip_theta_init) && std::abs(b1[G - 1]) > 1e-9)
    // start with the transverse load that turns the exit angle into the tip angle
    p[3] = std::remainder(tip_theta_init - theta_init, 2.0 * M_PI) / b1[G - 1];

  std::vector<cd> res(m);
  std::array<std::vector<cd>, 3> cum{std::vector<cd>(m), std::vector<cd>(m), std::vector<cd>(m)};
  std::vector<cd> z0(G), z1(G), z2(G);
  auto residuals = [&](const std::array<double, 5>& q) {
    for (size_t g = 0; g < G; ++g) {
      const cd e = std::polar(1.0, q[2] + q[3] * b1[g] + q[4] * b2[g]);
      z0[g] = e;
      z1[g] = e * b1[g];
      z2[g] = e * b2[g];
    }
    cd c0 = 0.0, c1 = 0.0, c2 = 0.0;
    const cd r0{q[0], q[1]};
    for (size_t j = 0; j < m; ++j) {
      const double qh = 0.25 * (knots[j + 1] - knots[j]);
      c0 += (z0[2 * j] + 2.0 * z0[2 * j + 1] + z0[2 * j + 2]) * qh;
      c1 += (z1[2 * j] + 2.0 * z1[2 * j + 1] + z1[2 * j + 2]) * qh;
      c2 += (z2[2 * j] + 2.0 * z2[2 * j + 1] + z2[2 * j + 2]) * qh;
      cum[0][j] = c0;
      cum[1][j] = c1;
      cum[2][j] = c2;
      const V2& t = j < K ? obs[j] : tip;
      res[j] = cd{t.u, t.v} - r0 - c0;
    }
  };

  const int k = axial ? 5 : 4;  // without the axial load the last parameter stays 0
  for (int iter = 0; iter < iters; ++iter) {
    residuals(p);
    // J^T J and J^T r of the model's Jacobian: d r / d r0 = (1, 0) and (0, 1); d r / d p[2 + c] = i cum[c]
    std::array<std::array<double, 5>, 5> jtj{};
    std::array<double, 5> jtr{};
    for (size_t j = 0; j < m; ++j) {
      std::array<double, 5> ju{1.0, 0.0, 0.0, 0.0, 0.0}, jv{0.0, 1.0, 0.0, 0.0, 0.0};
      for (int c = 0; c < 3; ++c) {
        ju[2 + c] = -cum[c][j].imag();
        jv[2 + c] = cum[c][j].real();
      }
      for (int a = 0; a < k; ++a) {
        jtr[a] += ju[a] * res[j].real() + jv[a] * res[j].imag();
        for (int b = a; b < k; ++b) jtj[a][b] += ju[a] * ju[b] + jv[a] * jv[b];
      }
    }
    // normal equations with column scaling (k x k, LU)
    std::array<double, 5> col{};
    for (int a = 0; a < k; ++a) col[a] = std::sqrt(jtj[a][a]) + 1e-12;
    std::array<std::array<double, 5>, 5> M{};
    std::array<double, 5> rhs{};
    for (int a = 0; a < k; ++a) {
      rhs[a] = jtr[a] / col[a];
      for (int b = 0; b < k; ++b) {
        const double v = a <= b ? jtj[a][b] : jtj[b][a];
        M[a][b] = v / (col[a] * col[b]);
      }
    }
    if (!solve_lu(M, rhs, k)) return std::nullopt;
    double step_pos = 0.0, step_rest = 0.0;
    for (int a = 0; a < k; ++a) {
      const double dp = rhs[a] / col[a];
      if (!std::isfinite(dp)) return std::nullopt;
      p[a] += dp;
      (a < 2 ? step_pos : step_rest) = std::max(a < 2 ? step_pos : step_rest, std::abs(dp));
    }
    // Gauss-Newton gains about three digits per step here: after a step below 0.05 px and 0.005 the next one
    // would change the angles by ~1e-5 rad, so it is not taken
    if (step_pos < 0.05 && step_rest < 0.005) break;
  }
  residuals(p);
  double sq = 0.0;
  for (size_t j = 0; j < K; ++j) sq += std::norm(res[j]);
  FitResult out;
  out.rms = std::sqrt(sq / static_cast<double>(K) / 2.0);  // both coordinates of the observations
  const double th0 = p[2] + p[3] * b1[0] + p[4] * b2[0];
  const double th1 = p[2] + p[3] * b1[1] + p[4] * b2[1];
  const double thb = p[2] + p[3] * b1[G - 1] + p[4] * b2[G - 1];
  // intersect the model's start tangent with the face line: r0 + s t0 = face_point + c face_dir
  const V2 t0{std::cos(th0), std::sin(th0)};
  const double cross = t0.u * face_dir.v - t0.v * face_dir.u;
  if (std::abs(cross) < 0.5) return std::nullopt;
  const double ru = face_point.u - p[0], rv = face_point.v - p[1];
  const double s_face = (ru * face_dir.v - rv * face_dir.u) / cross;
  const double kappa0 = (th1 - th0) / std::max(grid[1] - grid[0], 1e-9);
  out.a = {p[0] + s_face * t0.u, p[1] + s_face * t0.v};
  out.theta_a = th0 + kappa0 * s_face;
  out.theta_b = thb;
  out.p = p;
  return out;
}

V2 point2(const py::handle& h, const char* what) {
  auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(h);
  if (!a || a.ndim() != 1 || a.shape(0) != 2) throw std::invalid_argument(std::string(what) + ": need 2 values [px]");
  return {a.at(0), a.at(1)};
}

}  // namespace

PYBIND11_MODULE(_wire_fit, m) {
  m.doc() = "Gauss-Newton fit of the tip-loaded elastica to a centreline (ctr_vision.segment._elastica_fit).";
  m.def(
      "elastica_fit",
      [](py::handle obs_h, py::handle face_point, py::handle face_dir, double theta_init, py::handle tip,
         double tip_theta_init, int iters, bool axial) -> py::object {
        auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(obs_h);
        if (!a || a.ndim() != 2 || a.shape(1) != 2) throw std::invalid_argument("obs: need a K x 2 array [px]");
        std::vector<V2> obs(static_cast<size_t>(a.shape(0)));
        auto r = a.unchecked<2>();
        for (size_t i = 0; i < obs.size(); ++i) obs[i] = {r(i, 0), r(i, 1)};
        const V2 fp = point2(face_point, "face_point"), fd = point2(face_dir, "face_dir"), b = point2(tip, "tip");
        std::optional<FitResult> f;
        {
          py::gil_scoped_release nogil;
          f = elastica_fit(obs, fp, fd, theta_init, b, tip_theta_init, iters, axial);
        }
        if (!f) return py::none();
        py::array_t<double> av(2), pv(5);
        av.mutable_at(0) = f->a.u;
        av.mutable_at(1) = f->a.v;
        for (int i = 0; i < 5; ++i) pv.mutable_at(i) = f->p[i];
        return py::make_tuple(av, f->theta_a, f->theta_b, pv, f->rms);
      },
      py::arg("obs"), py::arg("face_point"), py::arg("face_dir"), py::arg("theta_init"), py::arg("tip"),
      py::arg("tip_theta_init"), py::arg("iters"), py::arg("axial"),
      "(A [px], theta_A, theta_B [rad], p (5,), rms [px]) or None; tip_theta_init NaN = none "
      "(ctr_vision.segment._elastica_fit).");
}
