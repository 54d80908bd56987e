// pybind11 views of ctr_common/rt.hpp for the extension modules of the real-time nodes (include after
// pybind11 and rt.hpp): what their Python side reads at 1-50 Hz (loop statistics, drop counts, publisher counts),
// and the reference loop, the same RtLoop with an empty tick, which the benchmarks run beside the suite.
#pragma once

#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "ctr_common/rt.hpp"

namespace ctr_rt_py {

namespace py = pybind11;

// {"times": tick times [monotonic s] of the last window_s (at most ~4 s), "now": monotonic now [s], "late_ticks", "lost_periods",
//  "ticks", "errors", "max_period": longest period since start [s], "gaps": [(end time, length)] of periods over
//  5 ms, "realtime": the thread's scheduling, "first": the first tick's time, "late_periods": periods over 1.1
//  periods since start, "hist": the periods since start in "hist_bin" [s] bins (the last one: overflow)}
inline py::dict loop_stats(ctr_rt::RtLoop& loop, double window_s = 1.0) {
  py::dict d;
  size_t n = static_cast<size_t>(std::ceil(window_s / loop.period())) + 2;
  d["times"] = loop.tick_times(n);
  d["now"] = ctr_rt::monotonic_now();
  d["late_ticks"] = loop.late_ticks();
  d["lost_periods"] = loop.lost_periods();
  d["ticks"] = loop.ticks();
  d["errors"] = loop.errors();
  d["max_period"] = loop.max_period();
  d["gaps"] = loop.gaps();
  d["realtime"] = loop.realtime();
  d["period"] = loop.period();
  d["first"] = loop.first_tick();
  d["late_periods"] = loop.late_periods();
  d["hist"] = loop.histogram();
  d["hist_bin"] = ctr_rt::RtLoop::kBin;
  return d;
}

// ({topic: {cause: (count, last detail)}}, {topic: accepted})
inline py::tuple drop_counts(ctr_rt::DropCounts& counts) {
  std::map<std::string, std::map<std::string, ctr_rt::DropRecord>> drops;
  std::map<std::string, uint64_t> accepted;
  {
    py::gil_scoped_release nogil;
    counts.snapshot(drops, accepted);
  }
  py::dict d;
  for (auto& [topic, causes] : drops) {
    py::dict c;
    for (auto& [cause, rec] : causes) c[py::str(cause)] = py::make_tuple(rec.count, rec.detail);
    d[py::str(topic)] = c;
  }
  return py::make_tuple(d, accepted);
}

// {topic: {"offered", "published", "overwritten", "busy", "errors"[, "tap", "tap_written", "tap_too_big"]}}
inline py::dict publisher_stats(ctr_rt::JointStatePublisher& pub) {
  py::dict d;
  for (size_t i = 0; i < pub.size(); ++i) {
    auto& c = pub.channel(i);
    py::dict e;
    e["offered"] = c.offered.load();
    e["published"] = c.published.load();
    e["overwritten"] = c.overwritten.load();
    e["busy"] = c.busy.load();
    e["errors"] = c.errors.load();
    if (c.tap) {
      e["tap"] = c.tap->name();
      e["tap_written"] = c.tap->written();
      e["tap_too_big"] = c.tap->too_big();
    }
    d[py::str(c.topic)] = e;
  }
  return d;
}

// An empty 1 kHz RtLoop: what no tick's work can explain, the machine's own floor (bench/reference_loop.py).
class ReferenceLoop {
 public:
  void start(double period, int priority) {
    loop_.start(period, priority, 1000000, [](int, double) {});
  }
  void stop() { loop_.stop(); }
  ctr_rt::RtLoop& loop() { return loop_; }

 private:
  ctr_rt::RtLoop loop_;
};

inline void bind_reference_loop(py::module_& m) {
  py::class_<ReferenceLoop>(m, "ReferenceLoop", py::module_local())
      .def(py::init<>())
      .def("start", &ReferenceLoop::start, py::arg("period"), py::arg("priority"))
      .def("stop", &ReferenceLoop::stop, py::call_guard<py::gil_scoped_release>())
      .def("loop_stats", [](ReferenceLoop& r, double w) { return loop_stats(r.loop(), w); }, py::arg("window_s") = 1.0);
}

}  // namespace ctr_rt_py
