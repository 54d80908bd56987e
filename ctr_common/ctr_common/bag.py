"""rosbag2 tools for the project's environment, where `ros2 bag` does not exist: record, play, info.

Built on the rosbags library; bags are rosbag2 directories (metadata.yaml + MCAP, zstd-compressed chunks), so
`ros2 bag info/play` on a ROS install reads them, and these tools read bags that `ros2 bag record` wrote
(MCAP or sqlite3).

    ctr-run ctr_common bag info BAG
    ctr-run ctr_common bag record -o BAG [TOPIC ...] [--all] [--duration S] [--exclude REGEX] [--tap TOPIC ...]
    ctr-run ctr_common bag recover BAG [-o OUT]    (a recording that was killed: everything up to its last chunk)
    ctr-run ctr_common bag play BAG [--rate R] [--topics T ...] [--loop] [--start-offset S] [--clock] [--report]

Timestamps are the receive times (nanoseconds, node clock), as `ros2 bag record` stores them. Playback keeps the
original timing (scaled by --rate) with a deadline clock: sleep, then a short spin-wait; --report prints the
timing error (actual minus scheduled publication time) percentiles.

A truncated, corrupt or wrong-version bag gives BagError with the reason (exit code 2 from the CLI), never a hang.

Nothing is lost silently.  The recorder counts, per topic, the messages its subscriptions never received, from
the publishers' own sequence numbers (rmw's publication_sequence_number: a gap between two consecutive samples of
one writer is a lost message), and stores the counts in the bag's metadata (custom_data ``ctr_stent.messages_lost``,
JSON {topic: count}; ``bag info`` prints them).  Its writer closes a chunk at least every ``chunk_period_s`` (1 s),
so a recorder that is killed leaves an MCAP file whose every chunk but the last is complete and readable; ``bag
recover`` turns it into a finished bag (its metadata then says ``ctr_stent.recovered``).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ctr_common.deadline import SchedFifo

STORAGE_ID = "mcap"


class BagError(RuntimeError):
    """A bag that cannot be read or written; the message says which bag and why."""


def typestore():
    """A rosbags typestore with the ROS 2 Jazzy types plus ctr_msgs (from its installed .msg/.srv files)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    msg_dir = _ctr_msgs_share()
    types = {}
    for f in sorted((msg_dir / "msg").glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(), f"ctr_msgs/msg/{f.stem}"))
    store.register(types)
    return store


def _ctr_msgs_share() -> Path:
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("ctr_msgs"))
    except Exception:  # noqa: BLE001 - a plain source checkout
        return Path(__file__).resolve().parents[2] / "ctr_msgs"


@dataclass
class BagInfo:
    path: Path
    storage: str
    duration_s: float
    start_ns: int
    end_ns: int
    message_count: int
    topics: dict[str, tuple[str, int]]  # topic -> (type, count)
    lost: dict[str, int] | None = None   # topic -> messages the recorder never received (None: not recorded here)
    recovered: str = ""                  # non-empty: the recording did not finish and was recovered

    def text(self) -> str:
        lost = {t: n for t, n in (self.lost or {}).items() if n}
        lines = [f"bag:        {self.path}", f"storage:    {self.storage}",
                 f"duration:   {self.duration_s:.3f} s", f"messages:   {self.message_count}",
                 f"lost:       {lost or 'none' if self.lost is not None else 'not counted'}"]
        if self.recovered:
            lines.append(f"recovered:  {self.recovered}")
        lines.append("topics:")
        w = max((len(t) for t in self.topics), default=0)
        for t, (typ, n) in sorted(self.topics.items()):
            lines.append(f"  {t:<{w}}  {n:>8}  {typ}")
        return "\n".join(lines)


def open_reader(path):
    """An open rosbags Reader, or BagError naming the bag and the reason."""
    from rosbags.rosbag2 import Reader

    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_dir() and not (path / "metadata.yaml").exists() and any(path.glob("*.mcap")):
        raise BagError(f"{path}: the recording did not finish (no metadata.yaml); `bag recover {path}` keeps every "
                       "complete chunk")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several kinds; all mean "unreadable"
        raise BagError(f"{path}: cannot open bag: {type(exc).__name__}: {exc}") from exc
    return reader


def _metadata(path) -> dict:
    """The rosbag2_bagfile_information mapping of a bag directory's metadata.yaml ({} when there is none)."""
    import yaml

    f = Path(path) / "metadata.yaml"
    if not f.is_file():
        return {}
    try:
        return (yaml.safe_load(f.read_text()) or {}).get("rosbag2_bagfile_information", {}) or {}
    except yaml.YAMLError as exc:
        raise BagError(f"{path}: metadata.yaml is not valid YAML: {exc}") from exc


def info(path) -> BagInfo:
    """Summary of a bag: duration, counts per topic (read from its metadata; messages are not decoded)."""
    r = open_reader(path)
    try:
        topics = {c.topic: (c.msgtype, c.msgcount) for c in r.connections}
        meta = _metadata(path)
        storage = meta.get("storage_identifier") or "?"
        custom = meta.get("custom_data") or {}
        lost = json.loads(custom[LOST_KEY]) if LOST_KEY in custom else None
        return BagInfo(Path(path), str(storage), r.duration * 1e-9, r.start_time, r.end_time, r.message_count,
                       topics, lost, custom.get(RECOVERED_KEY, ""))
    finally:
        r.close()


def read_messages(path, topics=None):
    """Yield (topic, msgtype, timestamp_ns, raw CDR bytes) in time order; BagError when the bag is damaged."""
    r = open_reader(path)
    try:
        conns = [c for c in r.connections if topics is None or c.topic in topics]
        try:
            for c, t, raw in r.messages(connections=conns):
                yield c.topic, c.msgtype, t, bytes(raw)
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise BagError(f"{path}: damaged bag while reading: {type(exc).__name__}: {exc}") from exc
    finally:
        r.close()


def decode_messages(path, topics=None):
    """Yield (topic, timestamp_ns, decoded rosbags message) for the chosen topics."""
    store = typestore()
    for topic, typ, t, raw in read_messages(path, topics):
        try:
            yield topic, t, store.deserialize_cdr(raw, typ)
        except Exception as exc:  # noqa: BLE001
            raise BagError(f"{path}: message on {topic} does not decode as {typ}: {exc}") from exc


LOST_KEY = "ctr_stent.messages_lost"  # bag metadata custom_data: JSON {topic: messages the recorder never received}
RECOVERED_KEY = "ctr_stent.recovered"  # ... set by recover(): the recording did not finish


class BagWriter:
    """Write raw CDR messages to a new rosbag2 MCAP bag (zstd chunks). Thread-safe; close() finishes the file.

    A chunk is closed (written and flushed) once it holds 1 MiB or is ``chunk_period_s`` [s] old, whichever comes
    first: a writer that dies loses at most that much (``recover``)."""

    def __init__(self, path, compress: bool = True, chunk_period_s: float = 1.0):
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: exists already; choose a new bag directory")
        self._store = typestore()
        self._w = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compress:
            self._w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._w.open()
        self._conns: dict[str, object] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._chunk_period = float(chunk_period_s)
        self._chunk_t0 = time.monotonic()
        self.count = 0
        self.late = 0

    def add_topic(self, topic: str, msgtype: str) -> None:
        with self._lock:
            if topic not in self._conns:
                self._conns[topic] = self._w.add_connection(topic, msgtype, typestore=self._store)

    def write(self, topic: str, t_ns: int, raw: bytes) -> None:
        """Append one message; after close() (a subscription callback still in flight) it is counted in
        `late`, not written."""
        with self._lock:
            if self._closed:
                self.late += 1
                return
            self._w.write(self._conns[topic], int(t_ns), raw)
            self.count += 1
            now = time.monotonic()
            if now - self._chunk_t0 >= self._chunk_period:
                self._chunk_t0 = now
                self._flush_chunk()

    def _flush_chunk(self) -> None:
        """Close the pending chunk and flush the file (rosbags' MCAP storage closes its chunks at 1 MiB only)."""
        storage = getattr(self._w, "storage", None)
        chunk = getattr(storage, "chunk", None)
        if chunk is None or not chunk.msgs:
            return
        storage.close_chunk()
        storage.bio.flush()

    def set_custom_data(self, key: str, value: str) -> None:
        """A key of the bag metadata's custom_data (written at close)."""
        with self._lock:
            self._w.set_custom_data(key, value)

    def close(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._w.close()




class Recorder:
    """Record topics from the ROS graph into a bag, as `ros2 bag record` does.

    Every ``discover_period_s`` an executor timer of ``node`` subscribes to the newly seen topics that match the
    selection, with the publishers' QoS and a reader history of ``depth`` messages (a topic seen with no publisher
    yet waits for its first one).  No executor callback takes
    the messages: a thread of the recorder's own takes what arrived, serialized, every ``take_period_s``
    (ctr_common.node_util.PolledSubscription) and writes it with its reception time as the bag time (rmw's
    received_timestamp, system clock [ns], as rosbag2's recv timestamp).  Why: taken by executor callbacks
    (SingleThreadedExecutor, raw), the two 1 kHz streams of the suite cost the demo's process 51 % of a core
    and still fell behind: the bag held 20000 of ~60000 measured_js messages, received 100 ms (p50) after
    their stamps, and a reliable reader that falls behind makes the publisher resend.  ``depth`` (default 1000:
    1 s of a 1 kHz stream) bounds what a stalled take loses.  close() stops the thread and finishes the bag.

    Beside a loaded real-time suite (the demo on 2 cores) the recorder should yield to it.  ``best_effort_topics``
    are subscribed best effort whatever their publishers offer: a reliable writer then sends to this reader
    without its acknowledgements and repairs (measured with the suite running and a second 1 kHz reader of
    measured_js, servo_jv, measured_js/throttled and sim/true_js: driver process 76.6 % of a core with the reader
    reliable, 58.7 % best effort; controller 77.8 / 72.8 %; ~41 / ~48 % without the reader).  ``nice`` (0-19)
    lowers the take thread's priority, so that the suite's nodes get the CPU first and the recorder what is left
    (what it then loses shows in the bag's message counts, never as a delay in the suite).  ``depths`` gives
    single topics a reader history of their own (the 1 kHz streams: several seconds of a stalled take).

    ``tap_topics`` are read from the record taps of their real-time publishers (ctr_common.tap: the same CDR
    bytes, from a shared-memory ring, with the publish time as the bag time) instead of a subscription, which
    would cost each publisher a send and a wake-up per message; a topic whose tap has not appeared
    ``tap_wait_s`` after the topic did is subscribed as any other.  A node that restarts writes a new tap, which
    is followed (what the old one still held is recorded first).

    ``lost()`` gives, per topic, the messages the subscriptions never received (SequenceGaps over the publishers'
    sequence numbers, or the taps' own numbers); close() stores them in the bag's metadata (``LOST_KEY``).
    """

    def __init__(self, node, path, topics=None, all_topics: bool = False, exclude: str | None = None,
                 depth: int = 1000, take_period_s: float = 0.01, discover_period_s: float = 0.2,
                 best_effort_topics: tuple = (), nice: int = 0, depths: dict | None = None,
                 tap_topics: tuple = (), tap_wait_s: float = 5.0):
        if not (depth >= 1 and take_period_s > 0 and discover_period_s > 0):
            raise ValueError(f"depth >= 1, take_period_s > 0 and discover_period_s > 0 needed, got {depth}, "
                             f"{take_period_s}, {discover_period_s}")
        if not 0 <= int(nice) <= 19:
            raise ValueError(f"nice must be in 0..19, got {nice!r}")
        self.node = node
        self.writer = BagWriter(path)
        self.wanted = None if all_topics else {node.resolve_topic_name(t) for t in (topics or [])}
        self.exclude = re.compile(exclude) if exclude else None
        self.depth = int(depth)
        self.depths = {node.resolve_topic_name(t): int(d) for t, d in (depths or {}).items()}
        if any(d < 1 for d in self.depths.values()):
            raise ValueError(f"depths must be >= 1, got {depths!r}")
        self.best_effort = {node.resolve_topic_name(t) for t in best_effort_topics}
        self.nice = int(nice)
        self.tap_topics = {node.resolve_topic_name(t) for t in tap_topics}
        self.tap_wait_s = float(tap_wait_s)
        self.taps: dict = {}            # topic -> (tap name, ctr_common._tap.TapReader)
        self._tap_seen: dict = {}       # topic -> monotonic time it was first seen without a tap
        self._pending: list = []        # messages read from a tap being replaced, written at the next take
        self.subs = {}
        self.gaps: dict[str, SequenceGaps] = {}
        self._declared = set()   # topics added to the bag (subscribed or still waiting for a publisher)
        self._lock = threading.Lock()  # self.subs: the executor's poll() adds, the take thread reads
        self._stop = threading.Event()
        self.timer = node.create_timer(discover_period_s, self.poll)
        self.poll()
        self._thread = threading.Thread(target=self._take_loop, args=(take_period_s,), daemon=True,
                                        name="bag-recorder")
        self._thread.start()

    def poll(self) -> None:
        """Subscribe to newly seen topics that match the selection."""
        from ctr_common.msg_yaml import import_interface
        from ctr_common.node_util import PolledSubscription, qos_of_publishers

        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subs or not types or topic in ("/rosout", "/parameter_events"):
                continue
            if topic in self.tap_topics and (self.wanted is None or topic in self.wanted) and self._follow_tap(
                    topic, types[0]):
                continue
            if self.wanted is not None and topic not in self.wanted:
                continue
            if self.exclude and self.exclude.search(topic):
                continue
            try:
                cls = import_interface(types[0])
            except ValueError:          # a type whose Python module is not installed here
                continue
            if topic not in self._declared:     # in the bag from the first sight, with or without messages
                self.writer.add_topic(topic, types[0])
                self._declared.add(topic)
            if not self.node.get_publishers_info_by_topic(topic):
                # only subscribers so far: the publishers' QoS is not known yet, and a reliable reader taken for
                # granted never matches a best-effort writer (the demo's bags held no microscope image: the vision
                # node subscribed before the microscope node published); a later poll subscribes
                continue
            sub = PolledSubscription(self.node, cls, topic,
                                     qos_of_publishers(self.node, topic, self.depths.get(topic, self.depth),
                                                       topic in self.best_effort), raw=True)
            with self._lock:
                self.subs[topic] = sub

    def _follow_tap(self, topic: str, type_name: str) -> bool:
        """Read ``topic`` from its newest live tap (opened, or switched to when its writer restarted); False when
        it has none and the wait for one is over (then it is subscribed)."""
        from ctr_common import tap

        names = tap.find(topic)
        current = self.taps.get(topic)
        if names and (current is None or current[0] != names[0]):
            try:
                reader = tap.open_reader(names[0])
            except RuntimeError:
                reader = None     # not whole yet: the next poll
            if reader is not None:
                if topic not in self._declared:
                    self.writer.add_topic(topic, type_name)
                    self._declared.add(topic)
                with self._lock:
                    if current is not None:   # the old writer's last messages first
                        self._pending += [(t, topic, raw) for _, t, raw in self._read_tap(topic, current[1])]
                    self.taps[topic] = (names[0], reader)
        if topic in self.taps:
            return True
        first = self._tap_seen.setdefault(topic, time.monotonic())
        return time.monotonic() - first < self.tap_wait_s

    def _read_tap(self, topic: str, reader) -> list:
        got = reader.read(self.depths.get(topic, self.depth) * 10)
        gaps = self.gaps.setdefault(topic, SequenceGaps())
        for seq, _, _ in got:
            gaps.add(seq)
        return got

    def _take_loop(self, period: float) -> None:
        if self.nice > 0:
            os.nice(self.nice)   # Linux: this thread only (the node's executor and DDS threads keep theirs)
        while not self._stop.wait(period):
            self._take()
        self._take()  # what arrived before close()

    def _take(self) -> None:
        with self._lock:
            subs = list(self.subs.items())
            got, self._pending = self._pending, []
            for topic, (_, reader) in self.taps.items():
                got += [(t, topic, raw) for _, t, raw in self._read_tap(topic, reader)]
        for topic, sub in subs:
            gaps = self.gaps.setdefault(topic, SequenceGaps())
            for raw, info in sub.take_all(limit=self.depths.get(topic, self.depth), info=True):
                gaps.add(info.get("publication_sequence_number"))
                got.append((info["received_timestamp"], topic, raw))
        got.sort(key=lambda m: m[0])  # in time order within a take (a reader sorts across chunks anyway)
        for t_ns, topic, raw in got:
            self.writer.write(topic, t_ns, raw)

    def lost(self) -> dict[str, int]:
        """Messages never received, per recorded topic (0 for a complete one)."""
        return {topic: self.gaps[topic].lost if topic in self.gaps else 0 for topic in sorted(self._declared)}

    def close(self) -> None:
        self.timer.cancel()
        self._stop.set()
        self._thread.join(timeout=5.0)
        with self._lock:
            for s in self.subs.values():
                s.close()
        self.writer.set_custom_data(LOST_KEY, json.dumps(self.lost(), sort_keys=True))
        self.writer.close()


class SequenceGaps:
    """Messages missing from one topic's stream, from its writers' publication sequence numbers (each writer
    numbers its samples 1, 2, 3, ...).  The message info does not say which writer sent a sample, so a topic with
    several writers is split into runs: a number that continues a run (last + 1) extends it; otherwise the run
    with the largest last number below it is extended and the numbers skipped are counted lost; a number below
    every run's starts a new run (another writer, or a writer seen late).  Exact for a topic with one writer (the
    1 kHz streams), a bound for several.  None (a middleware without sequence numbers) is ignored."""

    def __init__(self):
        self.runs: list[int] = []   # the last number of each run
        self.lost = 0
        self.received = 0

    def add(self, seq) -> None:
        if seq is None:
            return
        seq = int(seq)
        self.received += 1
        if seq <= 0:
            return
        for i, last in enumerate(self.runs):
            if seq == last + 1:
                self.runs[i] = seq
                return
        below = [(last, i) for i, last in enumerate(self.runs) if last < seq]
        if below:
            last, i = max(below)
            self.lost += seq - last - 1
            self.runs[i] = seq
        else:
            self.runs.append(seq)


def recover(path, out=None) -> tuple[Path, int]:
    """Turn a recording that did not finish (a killed recorder: an MCAP file with no summary, no metadata.yaml)
    into a finished bag at ``out`` (default <path>-recovered) with every message of its complete chunks; returns
    (out, messages).  BagError when there is nothing to recover."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
    if not files or not files[0].is_file():
        raise BagError(f"{path}: no MCAP file to recover")
    out = Path(out) if out is not None else path.with_name(path.name + "-recovered")
    schemas, channels, n = {}, {}, 0
    writer = BagWriter(out)
    try:
        for f in files:
            with open(f, "rb") as fh:
                try:
                    for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                        if isinstance(rec, Schema):
                            schemas[rec.id] = rec.name
                        elif isinstance(rec, Channel):
                            channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
                            writer.add_topic(*channels[rec.id])
                        elif isinstance(rec, Message) and rec.channel_id in channels:
                            writer.write(channels[rec.channel_id][0], rec.log_time, rec.data)
                            n += 1
                        elif isinstance(rec, Chunk):
                            pass
                except (McapError, EOFError, ValueError, OSError):
                    pass  # the truncated tail: everything before it is kept
        writer.set_custom_data(RECOVERED_KEY, f"from {path.name}: {n} messages of its complete chunks")
    finally:
        writer.close()
    if n == 0:
        raise BagError(f"{path}: no complete chunk to recover")
    return out, n


# /clock advances in steps of at most 1 ms of bag time (before the message that crosses the step), not once per
# message: a 1 kHz stream then costs one Clock per ms, not one per message (the nodes accept stamps up to 50 ms
# ahead of their clock, so a message is never "from the future" by the step)
CLOCK_STEP_NS = 1_000_000


class _ReadAhead:
    """Reads and decompresses a bag's messages in a thread of its own, ahead of their publication time, so that
    decompressing a chunk (tens of ms for a chunk of images) never delays a scheduled message (measured: p99
    timing error 20 ms with the reading in the publishing loop). Iterating yields (topic, t_ns, raw); a damaged
    bag raises its BagError in the iterating thread."""

    _END = object()

    PRELOAD_BYTES = 256e6  # bags smaller than this are read completely before the first publication

    def __init__(self, path, topics, first_ns: int, stop: threading.Event, depth: int = 20000,
                 ready_count: int = 2000):
        import queue

        size = sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file()) if Path(path).is_dir() else 0
        if size < self.PRELOAD_BYTES:
            # measured on the 5 MB fixtures at 2 kHz: a concurrent reader thread parsing in Python takes the GIL
            # from the publishing loop (p99 12 ms); read first, then play (p99 below 1 ms)
            depth, ready_count = 0, 1 << 62
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._ready = threading.Event()
        self._ready_count = ready_count
        self._error: BaseException | None = None
        self._stop = stop
        self._t = threading.Thread(target=self._run, args=(path, topics, first_ns), daemon=True,
                                   name="bag-read-ahead")
        self._t.start()

    def _run(self, path, topics, first_ns):
        import queue

        n = 0
        try:
            for topic, _typ, t_ns, raw in read_messages(path, topics):
                if t_ns < first_ns:
                    continue
                while not self._stop.is_set():
                    try:
                        self._q.put((topic, t_ns, raw), timeout=0.1)
                        break
                    except queue.Full:
                        self._ready.set()
                if self._stop.is_set():
                    return
                n += 1
                if n >= self._ready_count:
                    self._ready.set()
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            self._error = exc
        finally:
            self._ready.set()
            while not self._stop.is_set():
                try:
                    self._q.put(self._END, timeout=0.1)
                    break
                except queue.Full:
                    continue

    def wait_ready(self, timeout: float = 30.0) -> None:
        """Until the first messages are decoded (or the bag ended), so the first publication is on time."""
        self._ready.wait(timeout)

    def __iter__(self):
        while True:
            item = self._q.get()
            if item is self._END:
                if self._error is not None:
                    raise self._error
                return
            yield item


def play(node, path, rate: float = 1.0, topics=None, loop: bool = False, start_offset_s: float = 0.0,
         stop: threading.Event | None = None, wait_for_subscribers_s: float = 0.0,
         clock: bool = False, realtime_priority: int | None = None) -> np.ndarray:
    """Publish a bag's messages with their original timing (scaled by 1/rate) from `node`.

    Returns the timing errors [s] (actual minus scheduled publication time) of every message published.
    Messages earlier than start_offset_s after the bag's start are skipped. Raises BagError for a damaged bag.
    clock=True also publishes /clock (rosgraph_msgs/Clock) = the bag time, just before the first message of each
    1 ms of bag time (CLOCK_STEP_NS), as `ros2 bag play --clock` does: nodes started with use_sim_time:=true then
    judge the recorded stamps against the recorded time, so their staleness checks hold during a replay.
    realtime_priority (1-99): the publishing loop runs under SCHED_FIFO at that priority while it plays (the
    calling thread; restored afterwards, not inherited by processes it starts), sleeping to each message's
    instant without the normal-priority spin.  Measured with bench/bench_replay.py on the 2-core machine: timing
    error p99 0.14-0.18 ms at SCHED_FIFO 10 against 0.9-4.0 ms at normal priority.  Refused by the kernel (no
    CAP_SYS_NICE): a warning on stderr, and the loop plays at normal priority.
    """
    from rosgraph_msgs.msg import Clock

    from ctr_common.msg_yaml import import_interface
    from ctr_common.node_util import DEFAULT_QOS, IMAGE_QOS, LATCHED_QOS

    if not (rate > 0 and np.isfinite(rate)):
        raise ValueError(f"rate must be a positive number, got {rate}")
    bi = info(path)
    sel = [t for t in bi.topics if topics is None or t in topics]
    if topics is not None and (missing := set(topics) - set(bi.topics)):
        raise BagError(f"{path}: no topic(s) {sorted(missing)} in the bag; it has {sorted(bi.topics)}")
    pubs = {}
    for t in sel:
        typ = bi.topics[t][0]
        qos = IMAGE_QOS if typ == "sensor_msgs/msg/Image" else (
            LATCHED_QOS if t.rstrip("/").endswith(("estop", "controller/state")) else DEFAULT_QOS)
        try:
            cls = import_interface(typ)
        except (ImportError, AttributeError, ValueError) as exc:
            raise BagError(f"{path}: topic {t} has type {typ}, which this environment does not know ({exc}); "
                           f"leave it out with --topics") from exc
        pubs[t] = node.create_publisher(cls, t, qos)
    if wait_for_subscribers_s > 0:
        deadline = time.monotonic() + wait_for_subscribers_s
        while time.monotonic() < deadline and any(p.get_subscription_count() == 0 for p in pubs.values()):
            time.sleep(0.01)
    clock_pub = node.create_publisher(Clock, "/clock", 10) if clock else None
    stop = stop or threading.Event()
    t_first = bi.start_ns + int(start_offset_s * 1e9)
    # the read-ahead thread parses in Python: give the publishing loop the interpreter back within 0.5 ms
    # (CPython's default switch interval is 5 ms), for this call only
    switch = sys.getswitchinterval()
    sys.setswitchinterval(min(switch, 0.0005))
    try:
        return _play_loop(pubs, clock_pub, path, sel, t_first, rate, loop, stop, realtime_priority)
    finally:
        sys.setswitchinterval(switch)


def _play_loop(pubs, clock_pub, path, sel, t_first, rate, loop, stop, realtime_priority=None) -> np.ndarray:
    errors: list[float] = []
    while True:
        ahead = _ReadAhead(path, set(sel), t_first, stop)  # (its thread keeps the normal policy)
        ahead.wait_ready()
        with SchedFifo(realtime_priority, what="bag play") as fifo:
            done = _play_once(pubs, clock_pub, ahead, t_first, rate, stop, errors,
                              spin_s=0.0 if fifo.active else 0.0005)
        if done or not loop or stop.is_set():
            return np.asarray(errors)


def _play_once(pubs, clock_pub, ahead, t_first, rate, stop, errors, spin_s) -> bool:
    """Publish one pass of ``ahead`` on its schedule, appending each timing error [s]; True when stopped.
    Deadline clock: sleep to spin_s [s] before each instant, then spin (spin_s 0 under SCHED_FIFO, where the
    kernel wakes the thread in time, as in ctr_common.deadline)."""
    from rosgraph_msgs.msg import Clock

    last_clock_ns = -CLOCK_STEP_NS
    wall0 = time.perf_counter()
    for topic, t_ns, raw in ahead:
        target = wall0 + (t_ns - t_first) * 1e-9 / rate
        while True:
            if stop.is_set():
                return True
            dt = target - time.perf_counter()
            if dt <= 0:
                break
            if spin_s == 0.0:
                time.sleep(dt)
            elif dt > 2.0 * spin_s:
                time.sleep(dt - spin_s)
        if clock_pub is not None and t_ns - last_clock_ns >= CLOCK_STEP_NS:
            c = Clock()
            c.clock.sec, c.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
            clock_pub.publish(c)
            last_clock_ns = t_ns
        pubs[topic].publish(raw)
        errors.append(time.perf_counter() - target)
    return False


def _run_node(fn):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from ctr_common.node_util import init_rclpy

    init_rclpy(args=sys.argv[:1])
    node = Node("ctr_bag")
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    try:
        return fn(node, stop, SingleThreadedExecutor)
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bag", description="rosbag2 (MCAP) record / play / info without ros2cli")
    sub = p.add_subparsers(dest="verb", required=True)
    pi = sub.add_parser("info", help="summary of a bag")
    pi.add_argument("bag")
    pr = sub.add_parser("record", help="record topics into a new bag")
    pr.add_argument("topics", nargs="*")
    pr.add_argument("-o", "--output", required=True, help="new bag directory")
    pr.add_argument("-a", "--all", action="store_true", help="every topic seen on the graph")
    pr.add_argument("--exclude", help="regular expression of topics to leave out")
    pr.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: at Ctrl-C)")
    pr.add_argument("--tap", nargs="+", default=[], metavar="TOPIC",
                    help="read these topics from their real-time publishers' record taps (ctr_common.tap; the "
                         "nodes' record_tap parameter) instead of subscribing")
    pv = sub.add_parser("recover", help="finish a recording that was killed (every complete chunk)")
    pv.add_argument("bag")
    pv.add_argument("-o", "--output", help="new bag directory (default <bag>-recovered)")
    pp = sub.add_parser("play", help="publish a bag's messages with their original timing")
    pp.add_argument("bag")
    pp.add_argument("--rate", type=float, default=1.0, help="time factor (2: twice as fast)")
    pp.add_argument("--topics", nargs="+", help="only these topics")
    pp.add_argument("--loop", action="store_true")
    pp.add_argument("--start-offset", type=float, default=0.0, help="skip the first S seconds")
    pp.add_argument("--report", action="store_true", help="print the timing error percentiles")
    pp.add_argument("--clock", action="store_true", help="publish /clock from the bag (for use_sim_time nodes)")
    pp.add_argument("--realtime-priority", type=int, metavar="P",
                    help="play under SCHED_FIFO priority P (1-99; needs CAP_SYS_NICE): p99 timing error ~0.1-0.3 "
                         "ms instead of ~1-4 ms on a busy 2-core machine")
    a = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        if a.verb == "info":
            print(info(a.bag).text())
            return 0
        if a.verb == "recover":
            out, n = recover(a.bag, a.output)
            print(f"recovered {n} messages of {a.bag} into {out}")
            return 0
        if a.verb == "record":
            if not a.topics and not a.all:
                p.error("record needs topics or --all")

            def rec(node, stop, executor_cls):
                r = Recorder(node, a.output, a.topics, a.all, a.exclude, tap_topics=tuple(a.tap))
                ex = executor_cls()
                ex.add_node(node)
                t_end = time.monotonic() + a.duration if a.duration > 0 else float("inf")
                while not stop.is_set() and time.monotonic() < t_end:
                    ex.spin_once(timeout_sec=0.05)
                r.close()
                lost = {t: n for t, n in r.lost().items() if n}
                print(f"recorded {r.writer.count} messages on {len(r.subs) + len(r.taps)} topics ({len(r.taps)} from "
                      f"record taps) into {a.output}; "
                      f"messages lost: {lost or 'none'}")
                return 0

            return _run_node(rec)

        def ply(node, stop, _):
            err = play(node, a.bag, a.rate, a.topics, a.loop, a.start_offset, stop, wait_for_subscribers_s=1.0,
                       clock=a.clock, realtime_priority=a.realtime_priority)
            if a.report and err.size:
                print(f"published {err.size} messages; timing error p50 {np.median(err) * 1e3:.3f} ms, "
                      f"p99 {np.percentile(err, 99) * 1e3:.3f} ms, max {err.max() * 1e3:.3f} ms")
            return 0

        return _run_node(ply)
    except BagError as exc:
        print(f"bag: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
