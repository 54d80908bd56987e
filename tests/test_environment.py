"""The project's environment: every declared executable is where `ros2 run` looks and starts; processes started
by the project's helpers stay on the loopback with the session's ROS_DOMAIN_ID."""
import os
import subprocess
import time
from importlib.metadata import distribution
from pathlib import Path

import pytest

from ctr_common.launch import ExecutableNotFound, find_executable, ros_environment, start_node

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ["ctr_common", "ctr_kinematics", "ctr_vision", "ctr_force", "ctr_control", "ctr_sim", "ctr_console"]
# Node executables (run until stopped); everything else declared is a command-line tool (answers --help).
NODE_SUFFIX = "_node"


def declared_executables():
    out = []
    for pkg in PACKAGES:
        for ep in distribution(pkg).entry_points:
            if ep.group == "console_scripts":
                out.append((pkg, ep.name))
    return out


def test_packages_are_in_the_ament_index():
    from ament_index_python.packages import get_package_share_directory, get_packages_with_prefixes

    have = get_packages_with_prefixes()
    for pkg in PACKAGES + ["ctr_msgs"]:
        assert pkg in have, f"{pkg} missing from the ament index"
        assert (Path(get_package_share_directory(pkg)) / "package.xml").is_file()


def test_missing_executable_is_a_clear_error():
    with pytest.raises(ExecutableNotFound, match="no executable 'no_such_node'"):
        find_executable("ctr_common", "no_such_node")
    with pytest.raises(ExecutableNotFound, match="not in the ament index"):
        find_executable("no_such_package", "x")


# nodes of real devices: on a machine without the device they say so and exit with this code (their docstrings)
DEVICE_NODES = {("ctr_control", "joy_node"): (1, "no joystick")}
# parameters a node needs to start beside another session's: the console on a free port, not its 8090
NODE_PARAMETERS = {("ctr_console", "console_node"): {"port": 0}}


@pytest.mark.parametrize("pkg,exe", declared_executables())
def test_declared_executable_is_found_and_starts(pkg, exe, ros, tmp_path):
    path = find_executable(pkg, exe)
    assert path == Path(os.environ["AMENT_PREFIX_PATH"].split(":")[0]) / "lib" / pkg / exe
    if (pkg, exe) in DEVICE_NODES:
        code, text = DEVICE_NODES[(pkg, exe)]
        from ctr_control.joy_device import connected_devices

        if connected_devices():
            pytest.skip(f"{exe}: a device is connected to this machine")
        r = subprocess.run([str(path)], env=ros_environment(), capture_output=True, text=True, timeout=60)
        assert r.returncode == code and text in r.stderr and "Traceback" not in r.stderr, r.stderr
    elif exe.endswith(NODE_SUFFIX):
        proc = start_node(pkg, exe, log_dir=tmp_path, parameters=NODE_PARAMETERS.get((pkg, exe)))
        try:
            ros.wait_until(lambda: any(n for n, _ in ros.node.get_node_names_and_namespaces()
                                       if n not in ("ctr_test_helper",)) or not proc.alive(),
                           30.0, f"{pkg}/{exe} to join the ROS graph")
            assert proc.alive(), proc.log()
        finally:
            rc = proc.stop()
        assert rc in (0, -2, 130), f"{exe} exit code {rc} after SIGINT:\n{proc.log()}"
    else:
        r = subprocess.run([str(path), "--help"], env=ros_environment(), capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 0, r.stderr
        assert "usage" in r.stdout.lower()


def test_started_process_is_on_loopback_with_the_session_domain(tmp_path):
    env_before = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"  # even a careless caller cannot widen it
    try:
        proc = start_node("ctr_common", "topic", extra_args=["hz", "no_such_topic", "--wait", "30"],
                          log_dir=tmp_path)
    finally:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = env_before
    try:
        time.sleep(0.5)
        environ = Path(f"/proc/{proc.pid}/environ").read_bytes().split(b"\0")
        env = dict(kv.decode().split("=", 1) for kv in environ if b"=" in kv)
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        assert env["ROS_DOMAIN_ID"] == os.environ["ROS_DOMAIN_ID"]
    finally:
        proc.stop()
    assert ros_environment()["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_session_domain_is_reserved_against_other_sessions():
    # The id this session holds cannot be taken by another process (flock), so a second `make test` picks another.
    import fcntl

    d = os.environ["ROS_DOMAIN_ID"]
    with open(f"/tmp/ctr_stent_domain_{d}.lock", "a") as f:
        r = subprocess.run(["python", "-c", f"import fcntl,sys; f=open('/tmp/ctr_stent_domain_{d}.lock','a');"
                            "fcntl.flock(f, fcntl.LOCK_EX|fcntl.LOCK_NB)"], capture_output=True)
        assert r.returncode != 0, "another process could take this session's ROS_DOMAIN_ID"
        del fcntl, f
