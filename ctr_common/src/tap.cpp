// ctr_common._tap: Python's view of the record taps (ctr_common/include/ctr_common/tap.hpp), for the recorder
// (ctr_common.bag.Recorder) and the tests.  The writer is the real-time publisher thread's; it is bound here only
// so that the tests can write a tap without a node.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "ctr_common/tap.hpp"

namespace py = pybind11;

PYBIND11_MODULE(_tap, m) {
  m.doc() = "Record taps: serialized messages in a lock-free shared-memory ring (ctr_common/tap.hpp)";
  py::class_<ctr_rt::TapReader>(m, "TapReader")
      .def(py::init<const std::string&>(), py::arg("name"),
           "Map the tap ``name`` (a POSIX shared-memory name, '/ctr_stent_tap...') read-only; RuntimeError when "
           "there is none or it is not a whole version-1 tap.  Reading starts at the messages written after this.")
      .def(
          "read",
          [](ctr_rt::TapReader& r, size_t limit) {
            std::vector<ctr_rt::TapMessage> got;
            {
              py::gil_scoped_release nogil;
              got = r.read(limit);
            }
            py::list out;
            for (auto& msg : got)
              out.append(py::make_tuple(msg.seq, msg.stamp_ns,
                                        py::bytes(reinterpret_cast<const char*>(msg.data.data()), msg.data.size())));
            return out;
          },
          py::arg("limit") = 100000,
          "[(seq, stamp_ns, cdr bytes)] of the messages written since the last read, at most ``limit``, in order; "
          "the ones overwritten before they were read are added to lost")
      .def_property_readonly("lost", &ctr_rt::TapReader::lost)
      .def_property_readonly("written", &ctr_rt::TapReader::written)
      .def_property_readonly("writer_pid", &ctr_rt::TapReader::writer_pid)
      .def_property_readonly("topic", &ctr_rt::TapReader::topic)
      .def_property_readonly("type", &ctr_rt::TapReader::type)
      .def_property_readonly("n_slots", &ctr_rt::TapReader::n_slots);
  py::class_<ctr_rt::TapWriter>(m, "TapWriter")
      .def(py::init<const std::string&, const std::string&, const std::string&, uint32_t, uint32_t>(),
           py::arg("name"), py::arg("topic"), py::arg("type"), py::arg("n_slots"), py::arg("slot_size"))
      .def(
          "write",
          [](ctr_rt::TapWriter& w, py::bytes data, int64_t stamp_ns) {
            std::string s = data;
            return w.write(reinterpret_cast<const uint8_t*>(s.data()), s.size(), stamp_ns);
          },
          py::arg("data"), py::arg("stamp_ns"))
      .def_property_readonly("written", &ctr_rt::TapWriter::written)
      .def_property_readonly("too_big", &ctr_rt::TapWriter::too_big);
}
