"""ctr_common.rt.loop_criterion: each point against hand-computed limits on synthetic whole-run figures."""
from ctr_common.rt import loop_criterion


def run(rate_hz=1000.0, late=0, p99_s=1.02e-3, gaps=(), first=0.0, last=600.0, max_s=1.5e-3):
    return {"rate_hz": rate_hz, "late_periods": late, "p99_s": p99_s, "gaps": list(gaps), "first": first,
            "last": last, "max_s": max_s}


def test_the_rate_may_fall_short_by_0_02_percent_beyond_what_the_reference_lost():
    ideal = run()
    assert loop_criterion(run(999.81), ideal)["rate"][0]              # 0.19 Hz short of 1 kHz: within 0.2 Hz
    assert not loop_criterion(run(999.79), ideal)["rate"][0]          # 0.21 Hz short with an ideal reference
    vm = run(999.797)                                                 # the VM took 0.203 Hz from the empty loop
    assert loop_criterion(run(999.60), vm)["rate"][0]                 # 0.40 <= 0.2 + 0.203
    assert not loop_criterion(run(999.59), vm)["rate"][0]             # 0.41 > 0.403
    assert not loop_criterion(run(1000.41), vm)["rate"][0]


def test_late_periods_p99_and_gaps_against_the_reference():
    ref = run(late=100, p99_s=1.03e-3, gaps=[(10.0, 0.012)])
    assert loop_criterion(run(late=160), ref)["late"][0] and not loop_criterion(run(late=161), ref)["late"][0]
    assert loop_criterion(run(p99_s=1.05e-3), ref)["p99"][0]
    assert not loop_criterion(run(p99_s=1.051e-3), ref)["p99"][0]    # a reference under 1.05 ms gives no slack
    slow = run(p99_s=1.07e-3)
    assert loop_criterion(run(p99_s=1.07e-3), slow)["p99"][0]         # ... one over it gives its excess
    assert not loop_criterion(run(p99_s=1.071e-3), slow)["p99"][0]
    assert loop_criterion(run(gaps=[(10.004, 0.013)]), ref)["gaps"][0]        # the reference's gap, 4 ms apart
    assert not loop_criterion(run(gaps=[(20.0, 0.013)]), ref)["gaps"][0]      # a gap of the loop's own
    assert loop_criterion(run(), ref)["all"][0] and not loop_criterion(run(late=500), ref)["all"][0]
