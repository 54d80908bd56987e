"""Start ctr-stent nodes as their own processes, the way `ros2 run` finds them, and stop them cleanly.

No rclpy here: this module is used by the bringup, by `ctr-run` (the `ros2 run` of the project's environment,
which has no ros2cli) and by the tests.

Network hygiene (docs/environment.md "The network"): every process started here gets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the caller's environment explicitly opted in to a wider range
with CTR_ALLOW_SUBNET=1, and inherits the caller's ROS_DOMAIN_ID.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path


class ExecutableNotFound(LookupError):
    """The ament index does not list the package, or the package has no such executable."""


def find_executable(package: str, executable: str) -> Path:
    """Return <prefix>/lib/<package>/<executable>, found through the ament index exactly as `ros2 run` does.

    Raises ExecutableNotFound naming what is missing (and, for a known package, the executables it has).
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError as exc:
        raise ExecutableNotFound(f"package '{package}' is not in the ament index "
                                 f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r})") from exc
    path = prefix / "lib" / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        lib = prefix / "lib" / package
        have = sorted(p.name for p in lib.glob("*")) if lib.is_dir() else []
        raise ExecutableNotFound(f"package '{package}' has no executable '{executable}' at {path}; it has: {have}")
    return path


def list_executables(package: str) -> list[str]:
    """Names of the executables a package installs under <prefix>/lib/<package>/."""
    from ament_index_python.packages import get_package_prefix

    d = Path(get_package_prefix(package)) / "lib" / package
    return sorted(p.name for p in d.iterdir() if p.is_file() and os.access(p, os.X_OK)) if d.is_dir() else []


def ros_environment(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for a child node: the caller's, with LOCALHOST discovery enforced (see module doc).  The
    child chooses its DDS transport itself (ctr_common.node_util.init_rclpy)."""
    env = dict(os.environ)
    if env.get("CTR_ALLOW_SUBNET") != "1":
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    if extra:
        env.update(extra)
    return env


def ros_args(node_name: str | None = None, params_file: str | os.PathLike | None = None,
             parameters: dict | None = None, remaps: dict[str, str] | None = None) -> list[str]:
    """Command-line ROS arguments (--ros-args ...) for a node: name, parameters file, single parameters, remaps."""
    args = ["--ros-args"]
    if node_name:
        args += ["-r", f"__node:={node_name}"]
    if params_file:
        args += ["--params-file", str(params_file)]
    for k, v in (parameters or {}).items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        args += ["-p", f"{k}:={v}"]
    for a, b in (remaps or {}).items():
        args += ["-r", f"{a}:={b}"]
    return args if len(args) > 1 else []


@dataclass
class NodeProcess:
    """A node running as its own process. stop() ends it with SIGINT, then SIGTERM, then SIGKILL."""

    package: str
    executable: str
    popen: subprocess.Popen
    log_path: Path | None = None
    started_at: float = field(default_factory=time.monotonic)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stop(self, timeout: float = 5.0) -> int:
        """Stop the process (SIGINT, then SIGTERM, then SIGKILL after `timeout` s each); return its exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.popen.poll() is not None:
                break
            try:
                self.popen.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                continue
        rc = self.popen.wait()
        if sig == signal.SIGKILL:
            clean_shared_memory()  # a killed Fast DDS participant leaves its /dev/shm segments behind
        return rc

    def log(self) -> str:
        """What the process printed so far (stdout and stderr), when started with a log file."""
        return self.log_path.read_text(errors="replace") if self.log_path and self.log_path.exists() else ""


def start_node(package: str, executable: str, *, node_name: str | None = None, params_file=None,
               parameters: dict | None = None, remaps: dict[str, str] | None = None,
               extra_args: list[str] | None = None, env: dict[str, str] | None = None,
               log_dir: str | os.PathLike | None = None) -> NodeProcess:
    """Start <package> <executable> as its own process (found like `ros2 run`), output to log_dir/<name>.log."""
    exe = find_executable(package, executable)
    cmd = [str(exe), *(extra_args or []), *ros_args(node_name, params_file, parameters, remaps)]
    log_path = None
    if log_dir is not None:
        Path(log_dir).mkdir(parents=True, exist_ok=True)
        log_path = Path(log_dir) / f"{node_name or executable}.log"
        out = open(log_path, "wb")
    else:
        out = subprocess.DEVNULL
    popen = subprocess.Popen(cmd, env=ros_environment(env), stdout=out, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True)
    if out is not subprocess.DEVNULL:
        out.close()
    return NodeProcess(package, executable, popen, log_path)


def clean_shared_memory() -> None:
    """Remove Fast DDS shared-memory segments no live process holds (`fastdds shm clean`; ENVIRONMENT pitfall 8)."""
    tool = Path(sys.executable).parent / "fastdds"
    if tool.exists():
        subprocess.run([str(tool), "shm", "clean"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=30, check=False)


def main(argv: list[str] | None = None) -> int:
    """`ctr-run <package> <executable> [args...]` (= `ros2 run`) and `ctr-run --list <package>`."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "run":
        argv = argv[1:]
    p = argparse.ArgumentParser(prog="ctr-run", description="Run a package's node executable found through the "
                                "ament index, as `ros2 run` does (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).")
    p.add_argument("--list", action="store_true", help="list the package's executables")
    p.add_argument("package")
    p.add_argument("executable", nargs="?")
    p.add_argument("args", nargs=argparse.REMAINDER, help="passed on, e.g. --ros-args -p name:=value")
    a = p.parse_args(argv)
    try:
        if a.list or not a.executable:
            print("\n".join(list_executables(a.package)))
            return 0
        exe = find_executable(a.package, a.executable)
    except ExecutableNotFound as exc:
        print(f"ctr-run: {exc}", file=sys.stderr)
        return 1
    os.execve(str(exe), [str(exe), *a.args], ros_environment())
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main())
