"""ctr_common.cli's plain parts: when a tool's graph counts as discovered (GraphSettle, on a synthetic timeline),
the split of the ROS arguments, and the exit codes of a tool's endings."""
import signal

from ctr_common.cli import GraphSettle, Interrupted, StopFlag, ToolError, full_name, run_tool, split_ros_args


def _run(settle, timeline):
    """The first time [s] at which settle says done for [(t, snapshot, bare nodes)], else None."""
    for t, snap, bare in timeline:
        if settle.update(t, snap, bare):
            return t
    return None


def test_settles_after_the_minimum_wait_and_a_quiet_spell():
    s = GraphSettle(min_wait=1.0, quiet=0.3, max_wait=5.0)
    steps = [(i * 0.1, "own" if i < 5 else "own+driver", 0) for i in range(60)]
    assert abs(_run(s, steps) - 1.0) < 1e-9          # the driver appeared at 0.5 s: quiet by 0.8, min at 1.0


def test_a_late_change_restarts_the_quiet_spell():
    s = GraphSettle(min_wait=1.0, quiet=0.3, max_wait=5.0)
    steps = [(i * 0.1, "a" if i < 9 else "b", 0) for i in range(60)]      # a change at 0.9 s
    assert abs(_run(s, steps) - 1.2) < 1e-9


def test_a_half_discovered_node_is_waited_for_up_to_the_maximum():
    s = GraphSettle(min_wait=1.0, quiet=0.3, max_wait=2.0)
    assert abs(_run(s, [(i * 0.1, "a", 1 if i < 15 else 0) for i in range(60)]) - 1.5) < 1e-9
    s = GraphSettle(min_wait=1.0, quiet=0.3, max_wait=2.0)
    assert abs(_run(s, [(i * 0.1, "a", 1) for i in range(60)]) - 2.0) < 1e-9


def test_ros_arguments_are_split_off():
    assert split_ros_args(["pub", "-r", "5", "x", "--ros-args", "-r", "__ns:=/a"]) == (
        ["pub", "-r", "5", "x"], ["--ros-args", "-r", "__ns:=/a"])
    assert split_ros_args(["list"]) == (["list"], [])
    assert full_name("driver") == "/driver" and full_name("/a/b") == "/a/b"


def test_exit_codes(capsys):
    assert run_tool("t", lambda: 0) == 0
    assert run_tool("t", lambda: (_ for _ in ()).throw(Interrupted(signal.SIGTERM))) == 143
    assert run_tool("t", lambda: (_ for _ in ()).throw(KeyboardInterrupt())) == 130

    def bad():
        raise ToolError("no such node")

    assert run_tool("t", bad) == 1
    assert capsys.readouterr().err == "t: error: no such node\n"


def test_stop_flag_keeps_the_first_signal():
    f = StopFlag()
    assert not f
    f._handle(signal.SIGINT, None)
    f._handle(signal.SIGTERM, None)
    assert f and f.signum == signal.SIGINT
    try:
        f.check()
    except Interrupted as exc:
        assert exc.signum == signal.SIGINT
    else:
        raise AssertionError("check() did not raise")
