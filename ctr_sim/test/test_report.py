"""ctr_sim.report.supervisor_reasons: time per reason from controller/state's fault field."""
import numpy as np
import pytest

from ctr_sim.report import Series, supervisor_reasons


def test_reasons_are_timed_by_the_state_stream_and_capped_at_gaps():
    # 50 Hz states: 1 s of a hold, then 0.5 s of a hold plus a refusal, then a 5 s gap, then nothing
    t = np.concatenate([np.arange(50) * 0.02, 1.0 + np.arange(25) * 0.02, [6.5, 6.52]])
    fault = (["force sensing lost: no known tip force for 0.8 s"] * 50
             + ["refused: wire not parallel to x_T: 0.19 rad; force sensing lost: no known tip force for 2 s"] * 25
             + ["", ""])
    st = Series(t=t, v={"fault": np.array(fault)})
    got = {k: (total, first) for k, total, first in supervisor_reasons(st, gap_s=0.1)}
    assert set(got) == {"force sensing lost", "refused"}
    # 75 messages of 20 ms each, the last one before the 5 s gap counted 0.1 s (the cap), not 5 s
    assert got["force sensing lost"][0] == pytest.approx(74 * 0.02 + 0.1)
    assert got["refused"][0] == pytest.approx(24 * 0.02 + 0.1)
    assert got["force sensing lost"][1] == 0.0 and got["refused"][1] == pytest.approx(1.0)
    assert [k for k, _, _ in supervisor_reasons(st)][0] == "force sensing lost"   # longest first
    assert supervisor_reasons(Series(t=np.array([]), v={"fault": np.array([])})) == []


def test_the_scripted_operators_waits_come_from_the_joystick_diagnostics():
    from ctr_sim.report import RunData, metrics

    run = RunData(diag={"/ctr_joystick": {"paused_s": "12.340", "fault_recoveries": "2", "_message": "ok"},
                        "/ctr_microscope": {"stent_delivered": "false", "_message": "ok"}})
    out = metrics(run)
    assert out["operator_paused_s"] == 12.34 and out["operator_fault_resets"] == 2
    assert out["stent_delivered"] is False
    # a time-based script (no paused_s in its diagnostics) gives no such keys
    assert "operator_paused_s" not in metrics(RunData(diag={"/ctr_joystick": {"segment": "poke"}}))
