"""ctr_common.proc: the CPU meter over /proc and the machine-speed yardstick, against wall clocks and known work."""
import math
import subprocess
import sys
import time

import pytest

from ctr_common.proc import CpuMeter, cpu_seconds, reference_work_s


def test_cpu_meter_sees_a_busy_and_an_idle_process():
    # a child that spins for 0.6 s and one that sleeps: shares of a core near 1 and near 0 (at most the wall time)
    busy = subprocess.Popen([sys.executable, "-c", "import time\nt = time.time()\nwhile time.time() - t < 0.6: pass"])
    idle = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.6)"])
    meter = CpuMeter()
    meter.start({"busy": busy.pid, "idle": idle.pid})
    time.sleep(0.3)
    meter.sample()
    busy.wait()
    idle.wait()
    shares = meter.stop()
    assert 0.0 <= shares["idle"] < 0.2
    assert 0.2 < shares["busy"] <= 1.05       # it may share a core with the rest of the machine
    assert cpu_seconds(busy.pid) != cpu_seconds(busy.pid)   # gone: nan, counted up to its last sample


def test_reference_work_is_cpu_time_within_wall_time():
    # thread CPU time cannot exceed the wall time it was measured in: of five repeats, the three at least as long
    # as the median (returned) fit in the wall time of all five
    t0 = time.monotonic()
    w = reference_work_s(repeats=5)
    wall = time.monotonic() - t0
    assert 0.0 < 3 * w <= wall


def test_speed_factor_is_the_mean_reference_over_the_budgets_and_skips_bad_values():
    from ctr_common.proc import BUDGET_REFERENCE_WORK_S, speed_factor

    assert speed_factor([0.054, 0.108, float("nan"), -1.0, "x"]) == pytest.approx(3.0 * 0.027 / BUDGET_REFERENCE_WORK_S)
    assert speed_factor(BUDGET_REFERENCE_WORK_S) == pytest.approx(1.0)
    assert math.isnan(speed_factor([])) and math.isnan(speed_factor([float("inf"), 0.0]))
