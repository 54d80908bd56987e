"""Record taps: the 1 kHz streams of the real-time nodes, read by a recorder on the same host from shared memory.

A real-time node with ``record_tap`` true writes every message its compiled publisher thread sends (the same CDR
bytes) into a lock-free ring in POSIX shared memory (ctr_common/include/ctr_common/tap.hpp), named after the ROS
domain, the topic and the writer's pid.  The project's recorder (ctr_common.bag.Recorder, ``tap_topics``) reads
those topics from their taps instead of subscribing: on a 2-core VM each extra reader of a 1 kHz topic costs the
writer a loopback send and a wake-up of the reader per message, which nearly doubled the two real-time processes'
CPU.  The ring never blocks the writer; a reader that falls more than its length behind counts what it lost.
Nothing leaves the host: the ring is a file under /dev/shm, mode 0600.  No ROS here.
"""
from __future__ import annotations

import os
from pathlib import Path

PREFIX = "ctr_stent_tap"
SHM_DIR = Path("/dev/shm")


def _domain(domain: int | None) -> int:
    if domain is not None:
        return int(domain)
    try:
        return int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    except ValueError:
        return 0


def _key(topic: str) -> str:
    """A fully qualified topic as one shared-memory name component ('/sim/true_js' -> 'sim.true_js'; ROS names
    hold no dots, so the mapping is one to one)."""
    if not topic.startswith("/"):
        raise ValueError(f"tap: the topic must be fully qualified (/...), got {topic!r}")
    return topic.strip("/").replace("/", ".")


def tap_name(topic: str, pid: int | None = None, domain: int | None = None) -> str:
    """The shared-memory name ('/ctr_stent_tap.<domain>.<topic>.<pid>') of ``topic``'s tap written by ``pid``
    (default: this process) in ROS domain ``domain`` (default: ROS_DOMAIN_ID)."""
    return f"/{PREFIX}.{_domain(domain)}.{_key(topic)}.{os.getpid() if pid is None else int(pid)}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def find(topic: str, domain: int | None = None) -> list[str]:
    """The names of ``topic``'s taps whose writer is alive, newest first (a node restarted writes a new one)."""
    stem = f"{PREFIX}.{_domain(domain)}.{_key(topic)}."
    found = []
    for f in SHM_DIR.glob(stem + "*"):
        pid = f.name[len(stem):]
        if pid.isdigit() and _alive(int(pid)):
            try:
                found.append((f.stat().st_mtime, "/" + f.name))
            except OSError:
                continue
    return [name for _, name in sorted(found, reverse=True)]


def remove_stale(domain: int | None = None) -> int:
    """Unlink the taps of domain ``domain`` whose writer is gone (a SIGKILLed node cannot unlink its own);
    returns how many."""
    stem = f"{PREFIX}.{_domain(domain)}."
    n = 0
    for f in SHM_DIR.glob(stem + "*"):
        pid = f.name.rsplit(".", 1)[-1]
        if pid.isdigit() and not _alive(int(pid)):
            try:
                f.unlink()
                n += 1
            except OSError:
                pass
    return n


def open_reader(name: str):
    """A ctr_common._tap.TapReader of the tap ``name`` (RuntimeError when it is gone or not whole yet)."""
    from ctr_common._tap import TapReader

    return TapReader(name)
