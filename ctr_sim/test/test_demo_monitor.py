"""The demo's progress line (ctr_sim.demo.Monitor.line): what it shows from the live topics, without ROS."""
import pytest

from ctr_sim.demo import Monitor, _finite_float


class _Node:
    def create_subscription(self, *args, **kwargs):
        return None


def test_the_progress_line_shows_the_controllers_axial_load_when_it_has_one():
    m = Monitor(_Node())
    m.diag = {"ctr_controller: controller": {"feed_load_n": "-0.0123", "feed_bound_n": "0.0131"}}
    assert "axial 12.30 mN" in m.line(3.0)
    for absent in ("nan", "", "inf"):
        m.diag = {"ctr_controller: controller": {"feed_load_n": absent}}
        assert "axial" not in m.line(3.0)
    m.diag = {}
    assert "axial" not in m.line(3.0)


@pytest.mark.parametrize("text, value", [("0.5", 0.5), ("-1e-3", -1e-3), ("nan", None), ("x", None), (None, None)])
def test_finite_float(text, value):
    assert _finite_float(text) == value
