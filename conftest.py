"""Session-wide test set-up for every package's tests and tests/ (pytest rootdir = repository root).

- ROS_DOMAIN_ID: one of its own per test session (a lock per id, ctr_common.testing.domain_id_for_session), so
  two `make test` runs at once on one machine never talk to each other; every child process inherits it.
- ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST for this process and every child: nothing leaves the loopback.
- Fixtures: `ros` (an in-process RosTestContext), `ros_events` (the same on the EventsExecutor, for watching
  1 kHz topics) and `node_procs` (nodes as their own processes).
"""
import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")


def pytest_configure(config):
    if "CTR_TEST_DOMAIN_ID" in os.environ:          # a parent session reserved one already
        os.environ["ROS_DOMAIN_ID"] = os.environ["CTR_TEST_DOMAIN_ID"]
    else:
        try:
            from ctr_common.testing import domain_id_for_session
        except ImportError:  # pure-module tests can run without the ROS environment
            return
        os.environ["ROS_DOMAIN_ID"] = str(domain_id_for_session())
    config.stash_domain = os.environ["ROS_DOMAIN_ID"]


_SYSTEM_LOCK = None


def pytest_collection_modifyitems(session, config, items):
    """A session that runs real-time system tests (marker `system`: the whole suite as processes, latency bounds
    of 100-300 ms) takes a machine-wide lock before its first test and holds it to its end, so two such sessions
    on one machine run one after the other: two suites at 1 kHz do not fit on 2 cores together, and neither do
    one suite's latency bounds with another session's unit tests beside it (measured: with only the system tests
    taking turns, one of two concurrent `make test` failed a real-time bound, twice). Sessions without system
    tests (one package's unit tests) do not wait."""
    global _SYSTEM_LOCK
    if _SYSTEM_LOCK is not None or not any(it.get_closest_marker("system") is not None for it in items):
        return
    import fcntl
    import time

    f = open("/tmp/ctr_stent_system_tests.lock", "w")
    t0 = time.monotonic()
    deadline = t0 + 1200.0
    while True:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except OSError:
            if time.monotonic() > deadline:
                f.close()
                return  # give up waiting; run anyway (the bounds may then fail under the shared load)
            time.sleep(0.5)
    waited = time.monotonic() - t0
    if waited > 1.0:
        print(f"\n[conftest] waited {waited:.0f} s for another session's system tests", flush=True)
    _SYSTEM_LOCK = f


def pytest_report_header(config):
    return (f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}")


@pytest.fixture
def ros():
    """An rclpy context of the test's own with a spinning executor (ctr_common.testing.RosTestContext)."""
    from ctr_common.testing import RosTestContext

    ctx = RosTestContext()
    yield ctx
    ctx.shutdown()


@pytest.fixture
def ros_events():
    """Like `ros`, spun by rclpy's EventsExecutor: for tests that watch a running suite's 1 kHz topics (the
    SingleThreadedExecutor cannot keep up with them on 2 cores); callbacks must be plain appends."""
    from ctr_common.testing import RosTestContext

    ctx = RosTestContext(executor="events")
    yield ctx
    ctx.shutdown()


@pytest.fixture
def node_procs(tmp_path):
    """Start nodes as their own processes (`node_procs.start(pkg, exe, ...)`); all stopped after the test."""
    from ctr_common.testing import NodeProcesses

    procs = NodeProcesses(tmp_path / "node_logs")
    yield procs
    procs.stop_all()


def pytest_unconfigure(config):
    try:
        from ctr_common.launch import clean_shared_memory
    except ImportError:
        return
    clean_shared_memory()
