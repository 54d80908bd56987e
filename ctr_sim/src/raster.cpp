// ctr_sim._raster: the microscope renderer's anti-aliased coverage of a thick polyline (ctr_sim.render's
// thick_polyline_coverage is the documented entry point; this is its only implementation).
//
// The camera renders every frame on the path from exposure to vision's observation; in Python (numpy over a
// distance transform's candidate pixels) the coverage took most of a frame's render time.  Here every pixel
// near a chord gets its exact distance to the polyline in one pass, with the GIL released.
//
// Pixel (row r, column c) has its centre at (u, v) = (c, r) [px].  The coverage of a pixel is
// clip(0.5 - d, 0, 1), d the signed distance [px] of its centre to the thick polyline: the distance to the
// nearest chord minus the radius (round ends), cut by a flat face perpendicular to the end chord where asked
// (d = max(d, half-strip distance) for the pixels whose nearest chord is the end chord and that lie less than
// 2 radius + 1 px behind the face).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <tuple>
#include <vector>

namespace py = pybind11;

namespace {

struct Pt {
  double u, v;
};

// Signed distance to the half-strip {along <= 0, |lateral| <= radius} (along > 0 outside the face).
double half_strip_sdf(double along, double lateral, double radius) {
  const double qx = along, qy = lateral - radius;
  const double outside = std::hypot(std::max(qx, 0.0), std::max(qy, 0.0));
  return outside + std::min(std::max(qx, qy), 0.0);
}

using Coverage = std::tuple<py::array_t<int64_t>, py::array_t<int64_t>, py::array_t<double>>;

Coverage coverage(py::array_t<double, py::array::c_style | py::array::forcecast> points, double radius,
                  int height, int width, bool flat_start, bool flat_end) {
  if (points.ndim() != 2 || points.shape(1) != 2)
    throw py::value_error("points must be N x 2 (u, v) [px]");
  if (!(std::isfinite(radius) && radius > 0)) throw py::value_error("radius must be finite and > 0 [px]");
  if (height <= 0 || width <= 0) throw py::value_error("shape must be positive (height, width)");
  std::vector<Pt> pts;
  const auto p = points.unchecked<2>();
  for (py::ssize_t i = 0; i < p.shape(0); ++i) {
    const Pt q{p(i, 0), p(i, 1)};
    if (!(std::isfinite(q.u) && std::isfinite(q.v))) throw py::value_error("points must be finite");
    if (pts.empty() || std::hypot(q.u - pts.back().u, q.v - pts.back().v) > 1e-9) pts.push_back(q);
  }
  if (pts.size() < 2) throw py::value_error("polyline needs at least two distinct points");

  std::vector<int64_t> rows, cols;
  std::vector<double> alpha;
  {
    py::gil_scoped_release release;
    const double reach = radius + 0.5;  // beyond it the coverage is 0 (the face cut only raises d)
    double umin = pts[0].u, umax = umin, vmin = pts[0].v, vmax = vmin;
    for (const Pt& q : pts) {
      umin = std::min(umin, q.u), umax = std::max(umax, q.u);
      vmin = std::min(vmin, q.v), vmax = std::max(vmax, q.v);
    }
    const int c0 = std::max(0, static_cast<int>(std::floor(umin - reach)));
    const int c1 = std::min(width - 1, static_cast<int>(std::ceil(umax + reach)));
    const int r0 = std::max(0, static_cast<int>(std::floor(vmin - reach)));
    const int r1 = std::min(height - 1, static_cast<int>(std::ceil(vmax + reach)));
    const bool off_picture = c1 < c0 || r1 < r0;
    const int bw = c1 - c0 + 1, bh = r1 - r0 + 1;
    std::vector<double> best(off_picture ? 0 : static_cast<size_t>(bw) * bh, std::numeric_limits<double>::infinity());
    std::vector<int> chord_of(best.size(), -1);
    const int nchord = static_cast<int>(pts.size()) - 1;
    // Each chord in pieces of at most max(radius, 1) px, so that a piece's bounding box stays close to the band.
    const double step = std::max(radius, 1.0);
    for (int j = 0; j < nchord && !off_picture; ++j) {
      const Pt a = pts[j], b = pts[j + 1];
      const double len = std::hypot(b.u - a.u, b.v - a.v);
      const int pieces = std::max(1, static_cast<int>(std::ceil(len / step)));
      for (int k = 0; k < pieces; ++k) {
        const Pt s{a.u + (b.u - a.u) * k / pieces, a.v + (b.v - a.v) * k / pieces};
        const Pt e{a.u + (b.u - a.u) * (k + 1) / pieces, a.v + (b.v - a.v) * (k + 1) / pieces};
        const double du = e.u - s.u, dv = e.v - s.v, l2 = du * du + dv * dv;
        const int pc0 = std::max(c0, static_cast<int>(std::floor(std::min(s.u, e.u) - reach)));
        const int pc1 = std::min(c1, static_cast<int>(std::ceil(std::max(s.u, e.u) + reach)));
        const int pr0 = std::max(r0, static_cast<int>(std::floor(std::min(s.v, e.v) - reach)));
        const int pr1 = std::min(r1, static_cast<int>(std::ceil(std::max(s.v, e.v) + reach)));
        for (int r = pr0; r <= pr1; ++r) {
          const double ry = r - s.v;
          double* brow = &best[static_cast<size_t>(r - r0) * bw];
          int* crow = &chord_of[static_cast<size_t>(r - r0) * bw];
          for (int c = pc0; c <= pc1; ++c) {
            const double rx = c - s.u;
            const double t = std::clamp((rx * du + ry * dv) / l2, 0.0, 1.0);
            const double d = std::hypot(rx - t * du, ry - t * dv);
            if (d < brow[c - c0]) brow[c - c0] = d, crow[c - c0] = j;
          }
        }
      }
    }
    struct Face {
      bool on;
      int chord;
      Pt end, tangent;  // the end point and the outward unit tangent of its chord
    };
    auto face = [&](bool on, int chord, Pt end, Pt inner) {
      const double l = std::hypot(end.u - inner.u, end.v - inner.v);
      return Face{on, chord, end, Pt{(end.u - inner.u) / l, (end.v - inner.v) / l}};
    };
    const Face faces[2] = {face(flat_end, nchord - 1, pts[nchord], pts[nchord - 1]),
                           face(flat_start, 0, pts[0], pts[1])};
    for (int r = r0; r <= r1 && !off_picture; ++r) {
      for (int c = c0; c <= c1; ++c) {
        const size_t i = static_cast<size_t>(r - r0) * bw + (c - c0);
        if (!(best[i] < reach)) continue;
        double sdf = best[i] - radius;
        for (const Face& f : faces) {
          if (!f.on || chord_of[i] != f.chord) continue;
          const double ru = c - f.end.u, rv = r - f.end.v;
          const double along = ru * f.tangent.u + rv * f.tangent.v;
          if (along <= -2.0 * radius - 1.0) continue;
          const double lateral = std::abs(ru * f.tangent.v - rv * f.tangent.u);
          sdf = std::max(sdf, half_strip_sdf(along, lateral, radius));
        }
        const double a = std::clamp(0.5 - sdf, 0.0, 1.0);
        if (a > 0) rows.push_back(r), cols.push_back(c), alpha.push_back(a);
      }
    }
  }
  auto to_array = [](const auto& v) {
    using T = typename std::decay_t<decltype(v)>::value_type;
    py::array_t<T> out(static_cast<py::ssize_t>(v.size()));
    std::copy(v.begin(), v.end(), out.mutable_data());
    return out;
  };
  return Coverage{to_array(rows), to_array(cols), to_array(alpha)};
}

}  // namespace

PYBIND11_MODULE(_raster, m) {
  m.doc() = "The microscope renderer's thick-polyline coverage (ctr_sim.render.thick_polyline_coverage).";
  m.def("thick_polyline_coverage", &coverage, py::arg("points"), py::arg("radius"), py::arg("height"),
        py::arg("width"), py::arg("flat_start"), py::arg("flat_end"),
        "(rows, cols, alpha) of the pixels a thick polyline covers; see ctr_sim.render.");
}
