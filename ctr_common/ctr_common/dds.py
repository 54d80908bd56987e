"""The DDS transport of every ctr-stent process: UDP, no shared memory (pure: no rclpy).

Why.  Fast DDS's shared-memory transport delivers a sample by pushing its descriptor into the reader
process's port, under that port's interprocess mutex (boost::interprocess, no priority inheritance).  Every
thread of every process that writes to, or listens on, the port takes the same mutex.  A normal-priority
thread of another node (vision's worker publishing, a listener thread) that holds it when the scheduler
preempts it on these 2 shared cores makes the 1 kHz loop that publishes next wait behind it: the kernel stacks
of a stalled loop thread show it in futex_wait, in ``interprocess_mutex::lock`` under
``SharedMemManager::Port::try_push`` from ``rcl_publish``, for tens to hundreds of milliseconds.  A reader
process killed while it holds its port's mutex stands the controller's loop for Fast DDS's lock timeout (1 s),
so the stale-joint-state FAULT comes late (docs/safety.md, finding 8, with the figures before and after).  With
every participant on UDP, bench/soak.py shows no loop stall over 10 ms; the stalls left are the hypervisor's
(docs/timing.md, docs/limitations.md "Timing and CPU").

How. rmw_fastrtps adds a shared-memory and a UDPv4 transport of its own under
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, whatever the XML says, so switching the transport off is not enough:
the profile makes every participant announce one unicast data locator on the loopback, and with no shared-memory
locator announced nobody sends through shared memory. The data locator is UDPv6 ::1 where the IPv6 loopback
works (dds/localhost_udp.xml): Fast DDS sends a sample through every transport that supports the reader's
locator, so a UDPv4 data locator reached by rmw's UDPv4 transport and by ours had every sample sent twice
(dds/localhost_udp4.xml, the fallback on a host without IPv6). Every process must use it (a writer pushes into
the shared-memory port of any reader that announces one, and a writer without it cannot reach a reader on UDPv6;
/joy's readers listen on UDPv4 as well, for joystick drivers started outside the project): ``configure`` sets
FASTRTPS_DEFAULT_PROFILES_FILE in os.environ before rclpy creates the process's participant
(ctr_common.node_util.init_rclpy, the one place that calls rclpy.init); the processes a node, tool or test
starts inherit it, and each chooses again in its own init_rclpy.

Choice, from the environment:
  CTR_STENT_DDS_PROFILE unset or "auto": FASTRTPS_DEFAULT_PROFILES_FILE if the user set one (theirs wins;
      one of ours, inherited from a parent process, is chosen again for this process's discovery range),
      else dds/localhost_udp.xml under LOCALHOST (ROS_LOCALHOST_ONLY=1 too; dds/localhost_udp4.xml where a
      UDP socket cannot bind ::1), else dds/udp.xml (UDPv4 on every
      interface, for runs across hosts);
  "none": Fast DDS's defaults (shared memory on one host), e.g. to measure the difference;
  a path: that profile file.
Nothing is set for another RMW_IMPLEMENTATION than rmw_fastrtps_cpp / rmw_fastrtps_dynamic_cpp.
"""
from __future__ import annotations

import os
import socket
from collections.abc import MutableMapping
from pathlib import Path

PROFILE_DIR = Path(__file__).resolve().parent / "dds"
LOCALHOST_PROFILE = PROFILE_DIR / "localhost_udp.xml"
LOCALHOST4_PROFILE = PROFILE_DIR / "localhost_udp4.xml"
NETWORK_PROFILE = PROFILE_DIR / "udp.xml"
FASTDDS_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
CHOICE_ENV = "CTR_STENT_DDS_PROFILE"
FASTDDS_RMWS = ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")


def ipv6_loopback_works() -> bool:
    """A UDP socket can bind [::1] (not so where IPv6 is switched off, e.g. some containers)."""
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


def choose_profile(environ: MutableMapping[str, str], ipv6: bool | None = None) -> tuple[Path | None, str]:
    """(profile file to use or None for Fast DDS's defaults, why) for the environment ``environ``.

    ``ipv6``: whether the IPv6 loopback works (default: ipv6_loopback_works()).  Raises ValueError when
    CTR_STENT_DDS_PROFILE or a user's FASTRTPS_DEFAULT_PROFILES_FILE names a file that does not exist
    (Fast DDS would silently fall back to its defaults, shared memory included)."""
    rmw = environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") or "rmw_fastrtps_cpp"
    if rmw not in FASTDDS_RMWS:
        return None, f"RMW_IMPLEMENTATION={rmw}: not Fast DDS, its own transport"
    choice = environ.get(CHOICE_ENV, "auto").strip() or "auto"
    if choice == "none":
        return None, f"{CHOICE_ENV}=none: Fast DDS's default transports (shared memory on one host)"
    if choice != "auto":
        path = Path(choice)
        if not path.is_file():
            raise ValueError(f"{CHOICE_ENV}={choice!r} is not a file (expected auto, none or a Fast DDS XML profile)")
        return path, f"{CHOICE_ENV}"
    user = environ.get(FASTDDS_ENV, "").strip()
    ours = (LOCALHOST_PROFILE, LOCALHOST4_PROFILE, NETWORK_PROFILE)
    if user and Path(user) not in ours:  # one of ours is a parent's choice: choose again
        if not Path(user).is_file():
            raise ValueError(f"{FASTDDS_ENV}={user!r} is not a file")
        return Path(user), f"{FASTDDS_ENV} set before"
    localhost = (environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").strip().upper() == "LOCALHOST"
                 or environ.get("ROS_LOCALHOST_ONLY", "").strip() == "1")
    if localhost:
        if ipv6_loopback_works() if ipv6 is None else ipv6:
            return LOCALHOST_PROFILE, "LOCALHOST discovery: data by UDPv6 on ::1, discovery on 127.0.0.1, no shm"
        return LOCALHOST4_PROFILE, ("LOCALHOST discovery without IPv6: UDPv4 on 127.0.0.1 (every sample sent twice), "
                                    "no shared memory")
    return NETWORK_PROFILE, "discovery beyond this host: UDPv4 on every interface, no shared memory"


def configure(environ: MutableMapping[str, str] | None = None) -> str:
    """Set FASTRTPS_DEFAULT_PROFILES_FILE in ``environ`` (default os.environ) to the profile choose_profile
    picks, before the process's DDS participant exists; returns a one-line description for the log.  Idempotent;
    a Fast DDS that has already loaded its profiles in this process keeps them."""
    env = os.environ if environ is None else environ
    path, why = choose_profile(env)
    if path is None:
        return why
    env[FASTDDS_ENV] = str(path)
    return f"Fast DDS profile {path} ({why})"
