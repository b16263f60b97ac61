# Copyright 2026 cglp developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
The ``recorder`` node: write cglp topics to one rosbag2 bag with ``rosbags``.

Raw CDR from raw subscriptions goes straight into rosbags' storage writers
(:class:`cglp_ros.bag.writer.SplitBagWriter`: mcap chunks carry their CRC;
bag format version 9, which ``ros2 bag`` on Jazzy reads); each topic carries
the message definition and RIHS01 type hash from the rosbags Jazzy
typestore, and the QoS its publishers offer (``offered_qos_profiles``, from
``get_publishers_info_by_topic``), so ``ros2 bag info/play``,
``rosbags.rosbag2.Reader`` and ``rosbags.highlevel.AnyReader`` open the
recording as one bag.

Layout
    ``bag_path/metadata.yaml`` and ``bag_path/<name>_0.mcap``,
    ``<name>_1.mcap``, ... (``.db3`` with sqlite3; ``<name>`` is the
    directory's name), the layout of ``ros2 bag record --max-bag-duration``:
    the open file is closed (summary / commit) when a steady-clock
    (wall-time) timer of period ``max_bag_duration`` ticks or when it holds
    ``max_bag_size`` bytes, and ``metadata.yaml`` is rewritten atomically
    after every closed file.  The next file is opened by the first message
    after that, so an idle recorder writes no empty files.  Wall time, not
    message time, bounds what a SIGKILL can lose: at most the open file,
    i.e. about ``max_bag_duration`` of recording, however fast a lockstep
    simulation runs; the bag of the closed files stays readable, and
    ``cglp bag reindex`` / ``cglp analyze --recover`` account for the
    open one.

Signal handling
    ``rclpy.init(signal_handler_options=NO)``: rclpy installs no handlers, so
    neither KeyboardInterrupt nor ExternalShutdownException can fly out of the
    executor.  Our own SIGINT/SIGTERM/SIGHUP handlers only set a flag; the main
    loop spins with a short timeout, sees the flag, lets the reader thread take
    what the middleware has already delivered (until nothing new arrives for
    30 ms), closes the writer (metadata.yaml, mcap summary) in ``finally`` and
    shuts rclpy down.  A second signal skips the drain.

Throughput
    The executor never sees a recorded message: a reader thread waits on an
    rcl wait set of the subscriptions and takes every ready message at once
    (reader history :data:`RECORDER_QOS_DEPTH` per topic), a writer thread
    writes them in batches and closes the files, so neither the executor's
    per-message dispatch nor a file being closed holds the middleware up.
    ``scripts/recorder_throughput.py`` measures the sustained rate of the
    separate process against N topics at F Hz.  What is lost anyway (a
    recorder paused or starved for longer than the publishers' history) is
    counted from the sample index (:mod:`cglp_ros.bag.losses`) and reported:
    log, ``/diagnostics``, the bag's ``custom_data``, ``cglp analyze``.

Failures
    A write error (the disk full, the directory gone) stops recording with
    one ERROR line naming the file and the reason; the closed files and their
    metadata.yaml stay a readable bag; ``/diagnostics`` and ``cglp/recording``
    say ERROR (the controller acts on it: ``stop_on_recording_failure``).  A
    second recorder on a ``bag_path`` that one is writing refuses at start-up
    (:class:`BagPathLock`).

Message timestamps in the bag are receive times (system clock, or ROS time
with ``use_sim_time``) like ``ros2 bag record``; ``stamp_source:=header`` uses
the message's header stamp (the sample time k/fs) instead.
"""
from __future__ import annotations

import argparse
import atexit
from dataclasses import dataclass
import datetime
import importlib
from pathlib import Path
import re
import signal
import sys
import threading
import time

from cglp_core.errors import ParameterError
from cglp_ros import params as P
from cglp_ros.bag.writer import SplitBagWriter
from cglp_ros.nodes import qos as Q
from cglp_ros.nodes.common import (
    diagnostic_array,
    hardware_id,
    make_executor,
    one_line_error,
    raw_publisher,
    ros_process,
    spin_until,
    status_name,
    strip_ros_args,
    warn_if_discovery_open,
)
from cglp_ros.params import STAMP_SOURCES, STORAGES
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import decode_stamp, encode_clock
from rclpy.node import Node

DEFAULT_MAX_BAG_DURATION = P.by_name(P.RECORDER)['max_bag_duration'].default
BAG_VERSION = 9                     # rosbag2 metadata version written by Jazzy
DEFAULT_TOPICS = tuple(T.RECORDED)

_TYPE_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Z][A-Za-z0-9_]*)$')
_INFINITE = (9223372036, 854775807)          # RMW_DURATION_INFINITE as sec, nsec

PARAMETER_HELP = P.help_text(P.RECORDER, 'ROS parameters') + """
Layout: one rosbag2 bag, bag_path/metadata.yaml + <name>_0.mcap, <name>_1.mcap, ...
SIGINT/SIGTERM close the open file cleanly; SIGKILL loses at most the open file
(metadata.yaml is rewritten after every closed file; `cglp bag reindex` rebuilds it).
"""


class RecorderError(ParameterError):
    """A bad recorder parameter: the message names it and says why."""


@dataclass(frozen=True)
class TopicSpec:
    """One recorded topic: its name, type and what rosbags needs to describe it."""

    topic: str
    msgtype: str          # pkg/msg/Type
    msgdef: str           # ros2msg text (with dependencies)
    rihs01: str
    has_header: bool      # first field is std_msgs/Header (stamp_source=header)


# --------------------------------------------------------------------------- types

def normalize_msgtype(name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type`` (ValueError otherwise)."""
    m = _TYPE_RE.match(name.strip())
    if not m:
        raise RecorderError(f'message type {name!r} is not of the form pkg/msg/Type')
    return f'{m.group(1)}/msg/{m.group(2)}'


_TYPESTORE = None


def typestore():
    """
    Return the recorder's typestore: Jazzy, extended with installed types on demand.

    A copy of its own, so that registering an installed type here never
    changes how a bag reader decodes (the readers keep their definitions per
    reader, :mod:`cglp_ros.bag.msgtypes`).
    """
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import get_typestore, Stores
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


_BUILTINS = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
             'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring', 'time', 'duration'}


def _register_installed(msgtype: str, store, seen=None) -> None:
    """Register a type missing from the Jazzy typestore from its installed .msg file."""
    from rosbags.typesys import get_types_from_msg
    seen = set() if seen is None else seen
    if msgtype in store.fielddefs or msgtype in seen:
        return
    seen.add(msgtype)
    pkg, _, name = msgtype.split('/')
    shares = [Path(sys.prefix) / 'share' / pkg]          # pip-installed ROS wheels
    try:
        from ament_index_python.packages import get_package_share_directory
        shares.insert(0, Path(get_package_share_directory(pkg)))
    except Exception:  # noqa: BLE001,S110 - package unknown or no ament index
        pass
    path = next((d / 'msg' / f'{name}.msg' for d in shares
                 if (d / 'msg' / f'{name}.msg').is_file()), None)
    if path is None:
        raise RecorderError(f'message type {msgtype} is neither in the rosbags Jazzy '
                            f'typestore nor installed (no {pkg}/msg/{name}.msg found)')
    text = path.read_text()
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line or '=' in line.split()[0]:
            continue
        field_type = re.sub(r'\[.*\]$', '', line.split()[0]).split('<=')[0]
        if field_type in _BUILTINS:
            continue
        dep = field_type if '/' in field_type else f'{pkg}/{field_type}'
        if field_type == 'Header':
            dep = 'std_msgs/Header'
        _register_installed(normalize_msgtype(dep), store, seen)
    store.register(get_types_from_msg(text, msgtype))


def topic_spec(topic: str, msgtype: str) -> TopicSpec:
    """Describe one topic for the bag: message definition and hash from rosbags."""
    store = typestore()
    if msgtype not in store.fielddefs:
        _register_installed(msgtype, store)
    msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
    rihs01 = store.hash_rihs01(msgtype)
    _, fields = store.fielddefs[msgtype]
    has_header = bool(fields) and fields[0][1] == (fields[0][1][0], 'std_msgs/msg/Header')
    return TopicSpec(topic, msgtype, msgdef, rihs01, has_header)


def parse_topics(entries) -> list[tuple[str, str]]:
    """
    Parse and validate the topic entries.

    ``['/a', '/b=pkg/msg/T']`` -> ``[('/a', type), ('/b', 'pkg/msg/T')]``.
    """
    if isinstance(entries, str):
        entries = [entries]
    out: list[tuple[str, str]] = []
    for entry in entries:
        entry = str(entry).strip()
        name, sep, msgtype = entry.partition('=')
        name = name.strip()
        if not name:
            raise RecorderError(f'topics: empty topic name in {entry!r}')
        try:
            # relative names (cglp/error) resolve in the recorder's namespace
            from rclpy.validate_full_topic_name import validate_full_topic_name
            validate_full_topic_name(name if name.startswith('/') else '/' + name)
        except ImportError:
            pass
        except Exception as exc:  # noqa: BLE001 - rclpy's InvalidTopicNameException
            raise RecorderError(f'topics: invalid topic name {name!r}: {exc}') from None
        if sep:
            msgtype = normalize_msgtype(msgtype)
        elif name in T.KNOWN_TYPES or name.lstrip('/') in T.KNOWN_TYPES:
            # cglp/error and /cglp/error (the root namespace's) are both JointState
            msgtype = T.KNOWN_TYPES.get(name) or T.KNOWN_TYPES[name.lstrip('/')]
        else:
            raise RecorderError(f'topics: no type known for {name!r}; write it as '
                                f'{name}=pkg/msg/Type')
        if any(name == n for n, _ in out):
            raise RecorderError(f'topics: {name} is listed twice')
        out.append((name, msgtype))
    if not out:
        raise RecorderError('topics: the list is empty; nothing to record')
    return out


def _message_class(msgtype: str):
    pkg, sub, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.{sub}'), name)
    except (ImportError, AttributeError) as exc:
        raise RecorderError(f'message type {msgtype} is not importable in Python ({exc})') \
            from None


#: Durations at or beyond this are "infinite": rmw_time_t values of 2**31 s and more are
#: what the DDS implementations (and Foxy-era rmw) report for "no limit".
_INFINITE_NS = 2**31 * 10**9


def _bag_qos(qos):
    """Rosbags Qos describing an rclpy QoSProfile (stored as offered_qos_profiles)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    def t(d):
        ns = d.nanoseconds
        return QosTime(*_INFINITE) if ns <= 0 or ns >= _INFINITE_NS else \
            QosTime(*divmod(ns, 10**9))
    return Qos(history=QosHistory[qos.history.name], depth=qos.depth,
               reliability=QosReliability[qos.reliability.name],
               durability=QosDurability[qos.durability.name],
               deadline=t(qos.deadline), lifespan=t(qos.lifespan),
               liveliness=QosLiveliness[qos.liveliness.name],
               liveliness_lease_duration=t(qos.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions))


def check_bag_path(bag_path) -> Path:
    """Check the output directory: absent or empty (rosbags never overwrites)."""
    if not str(bag_path).strip():
        raise RecorderError('bag_path: empty')
    path = Path(bag_path).expanduser()
    if path.exists():
        if not path.is_dir():
            raise RecorderError(f'bag_path: {path} exists and is not a directory')
        try:
            names = [p.name for p in path.iterdir()]
        except OSError as exc:
            raise RecorderError(f'bag_path: cannot read {path}: {exc.strerror or exc}') from None
        # a lock file: another recorder may be writing it (BagPathLock tells which)
        if names and LOCK_NAME not in names:
            raise RecorderError(f'bag_path: {path} exists and is not empty; not overwriting')
    return path


def check_param(name: str, value):
    """Check a recorder parameter against the schema (RecorderError if not); return it."""
    reason = P.check_value(P.by_name(P.RECORDER)[name], value)
    if reason:
        raise RecorderError(reason)
    return value


def check_choice(name: str, value, choices) -> str:
    if value not in choices:
        raise RecorderError(f'{name}: {value!r} is not one of {", ".join(choices)}')
    return value


# --------------------------------------------------------------------------- core

#: The recorder's reader history per topic: what DDS holds for it while its reader thread
#: waits for the GIL or a writer stall (2 s of one 10 kHz topic).  The publishers keep only
#: QOS_DEPTH, so what the recorder has not received by then is gone.
RECORDER_QOS_DEPTH = 20_000
#: Messages waiting for the writer thread beyond this many bytes are dropped (and counted):
#: memory stays bounded when the disk is slower than the data for long.
MAX_QUEUE_BYTES = 512 * 1024 * 1024
#: The reader thread wakes at least this often (stop requests, the drain).
_WAIT_NS = 50_000_000
#: The recorder sends its progress again this often (s), moved or not.
PROGRESS_PERIOD_S = 0.1
#: The lock file in a bag directory that a recorder is writing.
LOCK_NAME = '.cglp_recorder.lock'


def recorder_qos():
    """Return the QoS of the recorder's subscriptions: the data QoS with a deep history."""
    qos = T.data_qos()
    qos.depth = RECORDER_QOS_DEPTH
    return qos


class BagPathLock:
    """
    Hold ``bag_path/.cglp_recorder.lock`` (``flock``) while a recorder writes ``bag_path``.

    A second recorder on the same path finds the lock taken and refuses at
    start-up, naming the holder's pid.  The kernel releases the lock when its
    holder dies (even by SIGKILL); :meth:`release` also removes the file, so a
    closed bag holds only its own files.
    """

    def __init__(self, root: Path):
        import errno
        import fcntl
        import os
        self.path = root / LOCK_NAME
        try:
            root.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise RecorderError(f'bag_path: cannot write {root}: '
                                f'{exc.strerror or exc}') from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = ''
            try:
                holder = os.pread(fd, 64, 0).decode(errors='replace').strip()
            except OSError:
                pass
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                raise RecorderError(
                    f'bag_path: {root} is being written by another recorder'
                    f'{f" (pid {holder})" if holder else ""}; choose another bag_path') from None
            raise RecorderError(f'bag_path: cannot lock {self.path}: '
                                f'{exc.strerror or exc}') from None
        self._fd = fd
        others = [p.name for p in root.iterdir() if p.name != LOCK_NAME]
        if others:
            self.release()
            raise RecorderError(f'bag_path: {root} exists and is not empty; not overwriting')
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f'{os.getpid()}\n'.encode(), 0)
        except OSError:
            pass                  # the pid is a courtesy in the error of a second recorder

    def release(self) -> None:
        """Remove the lock file and release the lock (idempotent)."""
        import os
        if self._fd is None:
            return
        try:
            self.path.unlink()
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None


_SPLIT, _CLOSE = object(), object()      # writer-thread requests in the queue


class BagRecorder:
    """
    Record topics of ``node`` into one rosbag2 bag at ``bag_path``, file by file.

    Usable in any node/process (one executor).  The subscriptions are taken
    by a reader thread of their own (an rcl wait set, every ready message
    taken at once), not by the executor, and the messages are written in
    batches by a writer thread: the executor's per-message dispatch and the
    disk's stalls (a chunk, a file closed) never hold the middleware's
    history up.  A steady-clock timer (period ``max_bag_duration``) on
    ``node`` closes the open storage file; a 0.1 s one logs the publishers
    matched.  Call :meth:`close` (idempotent, thread-safe; also run at
    interpreter exit) to drain, close the open file and write the final
    metadata.yaml.

    Losses are counted, never silent: the holes in the sample index of every
    ``sensor_msgs/JointState`` topic (:class:`cglp_ros.bag.losses.SampleGapTracker`),
    the messages dropped when the writer fell more than ``MAX_QUEUE_BYTES``
    behind, and a write error (the disk full, the directory gone), after
    which the recorder stops writing (``failed`` says why; what was written
    stays readable: the closed files and their metadata.yaml).  The counts
    go into the bag's ``custom_data`` with every metadata.yaml written.

    ``on_failure(reason)`` is called once, from the thread that met the error.
    ``skip_own``: a ``/diagnostics`` message holding these bytes (the
    recorder node's own status name) is not recorded, so that a bag holds
    what the recorded nodes said, whoever records them.
    """

    def __init__(self, node, bag_path, topics=DEFAULT_TOPICS, *, storage: str = 'mcap',
                 max_bag_duration: float = DEFAULT_MAX_BAG_DURATION, max_bag_size: int = 0,
                 stamp_source: str = 'receive', qos=None, callback_group=None,
                 on_failure=None, skip_own: bytes = b'', on_progress=None,
                 keep_diagnostics=None):
        from rclpy.clock import Clock, ClockType

        from cglp_ros.bag.losses import SampleGapTracker

        self.node = node
        self.storage = check_choice('storage', storage, STORAGES)
        self.max_bag_duration = float(check_param('max_bag_duration', max_bag_duration))
        self.max_bag_size = int(check_param('max_bag_size', max_bag_size))
        self.stamp_source = check_choice('stamp_source', stamp_source, STAMP_SOURCES)
        # the bag holds the fully qualified names: /axis1/cglp/error under /axis1
        pairs = [(node.resolve_topic_name(n), t) for n, t in parse_topics(topics)]
        self.root = check_bag_path(bag_path)
        classes = [_message_class(t) for _, t in pairs]
        self.specs = [topic_spec(n, t) for n, t in pairs]
        if self.stamp_source == 'header':
            bad = [s.topic for s in self.specs if not s.has_header]
            if bad:
                raise RecorderError(f'stamp_source: header, but {", ".join(bad)} has no header')
        self.qos = recorder_qos() if qos is None else qos
        self._path_lock = BagPathLock(self.root)

        self._lock = threading.Lock()
        try:
            self.writer = SplitBagWriter(
                self.root, storage=self.storage, version=BAG_VERSION,
                max_bytes=self.max_bag_size,
                custom_data={'cglp.recorder.max_bag_duration': f'{self.max_bag_duration:g}',
                             'cglp.recorder.max_bag_size': str(self.max_bag_size),
                             'cglp.recorder.stamp_source': self.stamp_source},
                ignore=(LOCK_NAME,), refresh_qos=lambda _index: self._refresh_offered())
        except OSError as exc:
            self._path_lock.release()
            raise RecorderError(f'bag_path: cannot write {self.root}: '
                                f'{exc.strerror or exc}') from None
        for spec in self.specs:
            self.writer.add_topic(spec.topic, spec.msgtype, msgdef=spec.msgdef,
                                  rihs01=spec.rihs01)
        self._closed = False
        self.failed = ''                  # why recording stopped, '' while it works
        self._on_failure = on_failure
        self.message_count = 0            # messages written, all files
        self.received = 0                 # messages taken from the middleware
        self.dropped = 0                  # taken but not written: writer too far behind
        self.unwritten = 0                # taken after a failure
        self.reader_cpu_s = self.writer_cpu_s = 0.0     # CPU time of the two threads
        self.counts = {s.topic: 0 for s in self.specs}
        self.matched = {s.topic: 0 for s in self.specs}
        self._tracked = [s.msgtype == T.JOINT_STATE for s in self.specs]
        self._skip_own = skip_own
        self._keep_diagnostics = keep_diagnostics
        self.foreign_diagnostics = 0      # /diagnostics messages of other namespaces, not kept
        self._own_index = [s.msgtype == T.DIAGNOSTIC_ARRAY for s in self.specs]
        # the recorder node's own /diagnostics publisher is not one the log should count
        self._own_pubs = [int(bool(skip_own) and s.topic == T.DIAGNOSTICS) for s in self.specs]
        self.gaps = SampleGapTracker(len(self.specs))
        # the newest sample stamp written per sample-stamped topic (None: none yet), and
        # their minimum, the progress: every topic is written up to that sample
        self._latest_ns: list[int | None] = [None] * len(self.specs)
        self.progress_ns: int | None = None
        self._on_progress = on_progress
        # the offered QoS of every publisher seen, per topic: gid -> rosbags Qos
        self.offered: dict[str, dict[tuple, object]] = {s.topic: {} for s in self.specs}

        use_sim = node.has_parameter('use_sim_time') and node.get_parameter('use_sim_time').value
        if use_sim:
            clock = node.get_clock()
            self._receive_ns = lambda: clock.now().nanoseconds
        else:
            self._receive_ns = None       # the middleware's receive time of each message

        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.type_support import check_is_valid_msg_type
        for cls in classes:
            check_is_valid_msg_type(cls)           # imports the C type support as rclpy does
        self._classes = classes
        self._handles = []
        # each topic's qos_overrides.<topic>.subscription.* apply, as on the other nodes
        # (a best-effort encoder driver is recorded by a best-effort subscription)
        self.topic_qos = [Q.declare_overrides(node, spec.topic, self.qos) for spec in self.specs]
        for spec, cls, qos in zip(self.specs, classes, self.topic_qos):
            with node.handle:
                self._handles.append(_rclpy.Subscription(
                    node.handle, cls, spec.topic, qos.get_c_qos_profile()))
        self._wake = _rclpy.GuardCondition(node.context.handle)
        self._waitset = _rclpy.WaitSet(len(self._handles), 1, 0, 0, 0, 0, node.context.handle)
        self._queue: list = []
        self._queued_bytes = 0
        self._cv = threading.Condition()
        self._stop_reader = self._stop_writer = False
        self._split_pending = False
        self._reader = threading.Thread(target=self._read_loop, name='recorder-reader',
                                        daemon=True)
        self._writer = threading.Thread(target=self._write_loop, name='recorder-writer',
                                        daemon=True)
        self._timer = None
        if self.max_bag_duration > 0:
            self._timer = node.create_timer(self.max_bag_duration, self.split,
                                            callback_group=callback_group,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._match_timer = node.create_timer(0.1, self._poll_matched,
                                              callback_group=callback_group,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._reader.start()
        self._writer.start()
        # Close on interpreter exit too; unregistered in close() so that the many
        # recorders of one `cglp experiment` do not stay alive until exit.
        atexit.register(self.close)

    # ---------------------------------------------------------------- taking
    def _read_loop(self) -> None:
        """Reader thread: wait for the subscriptions, take every ready message, queue them."""
        ws, handles, classes, wake = self._waitset, self._handles, self._classes, self._wake
        receive_ns = self._receive_ns
        while not self._stop_reader:
            ws.clear_entities()
            for h in handles:
                ws.add_subscription(h)
            ws.add_guard_condition(wake)
            ws.wait(_WAIT_NS)
            batch = []
            size = 0
            for i, (h, cls) in enumerate(zip(handles, classes)):
                with h:
                    while True:
                        got = h.take_message(cls, True)
                        if got is None:
                            break
                        raw, info = got
                        batch.append((i, raw, info['received_timestamp']))
                        size += len(raw)
            self.reader_cpu_s = time.thread_time()
            if not batch:
                continue
            if receive_ns is not None:                 # use_sim_time: ROS time of the take
                now = receive_ns()
                batch = [(i, raw, now) for i, raw, _ in batch]
            self.received += len(batch)
            with self._cv:
                if self._queued_bytes + size > MAX_QUEUE_BYTES:
                    self.dropped += len(batch)
                else:
                    self._queue.append(batch)
                    self._queued_bytes += size
                    self._cv.notify()

    def _write_loop(self) -> None:
        """
        Writer thread: write the queued batches, and split or close when asked.

        Every storage operation runs here, in one thread: sqlite3 objects may
        not be used from another, and a file closed by the split timer does
        not hold the executor up.
        """
        while True:
            with self._cv:
                while not self._queue and not self._stop_writer:
                    self._cv.wait(0.1)
                if not self._queue:
                    return
                items, self._queue, self._queued_bytes = self._queue, [], 0
            with self._lock:
                for item in items:
                    if item is _SPLIT:
                        self._split_pending = False
                        self._split()
                    elif item is _CLOSE:
                        self._close()
                    else:
                        self._write_batch(item)
            self._report_progress()
            self.writer_cpu_s = time.thread_time()

    def _report_progress(self) -> None:
        """Writer thread, after the batches written: hand on a progress that moved."""
        seen = [ns for ns in self._latest_ns if ns is not None]
        progress = min(seen) if seen else None
        if progress is None or progress == self.progress_ns:
            return
        self.progress_ns = progress
        if self._on_progress is not None:
            self._on_progress(progress)

    def _enqueue(self, item) -> None:
        with self._cv:
            self._queue.append(item)
            self._cv.notify()

    def _write_batch(self, batch) -> None:
        """Write ``[(topic index, raw, receive ns), ...]`` (caller holds the lock)."""
        if self._closed or self.failed:
            self.unwritten += len(batch)
            return
        header = self.stamp_source == 'header'
        writer, counts, specs, tracked, gaps, latest = (self.writer, self.counts, self.specs,
                                                        self._tracked, self.gaps,
                                                        self._latest_ns)
        skip, own, keep = self._skip_own, self._own_index, self._keep_diagnostics
        done = written = 0
        try:
            for i, raw, received in batch:
                done += 1
                if own[i]:
                    if skip and skip in raw:
                        continue                    # the recorder's own status
                    if keep is not None and not keep(raw):
                        self.foreign_diagnostics += 1
                        continue
                sample_ns = None
                if tracked[i] or header:
                    try:
                        sec, nsec = decode_stamp(raw)
                        sample_ns = sec * 1_000_000_000 + nsec
                    except ValueError:
                        sample_ns = None            # malformed: recorded, not tracked
                if writer.open_file is None:
                    # a new file's channel records carry the publishers' QoS: look now,
                    # once per file, in case a match event came before the graph had it
                    self._refresh_offered()
                writer.write(i, sample_ns if header and sample_ns is not None else received,
                             raw)
                written += 1
                counts[specs[i].topic] += 1
                if tracked[i] and sample_ns is not None:
                    gaps.add(i, sample_ns)
                    latest[i] = sample_ns
        except Exception as exc:  # noqa: BLE001 - OSError, sqlite3's "disk is full", ...
            self.unwritten += len(batch) - done + 1
            self._fail(exc)
        finally:
            self.message_count += written

    def _make_callback(self, index: int):
        """Return ``callback(raw)`` that queues one message of topic ``index`` (in-process use)."""
        def callback(raw: bytes) -> None:
            self.received += 1
            self._enqueue([(index, raw, time.time_ns() if self._receive_ns is None
                            else self._receive_ns())])
        return callback

    # ---------------------------------------------------------------- failure
    def _fail(self, exc: BaseException) -> None:
        """Stop writing after a write error (caller holds the lock); keep what is readable."""
        if self.failed:
            return
        what = getattr(exc, 'strerror', None) or f'{type(exc).__name__}: {exc}'
        where = getattr(exc, 'filename', None) or self.writer.open_file or self.root
        self.failed = f'{where}: {" ".join(str(what).split())}; recording stopped'
        # the open file cannot be finished: drop its pending data, keep the closed files
        # and their metadata.yaml (rewritten with the failure if the disk takes it)
        try:
            self.writer.abort()
        except Exception:  # noqa: BLE001 - best effort: the disk already failed
            pass
        self._write_loss_record()
        if self._on_failure is not None:
            try:
                self._on_failure(self.failed)
            except Exception:  # noqa: BLE001 - a reporting hook must not stop the recorder
                pass

    def _write_loss_record(self) -> None:
        """Put the loss counts into custom_data; after a failure, rewrite metadata.yaml."""
        from cglp_ros.bag.losses import custom_data
        from cglp_ros.bag.writer import write_metadata
        self.writer.custom_data.update(custom_data(
            self.gaps, [s.topic for s in self.specs], self.dropped, self.failed))
        if self.failed:
            try:
                write_metadata(self.root, self.writer.metadata())
            except OSError:
                pass                        # the previous metadata.yaml stays as it was

    @property
    def lost(self) -> int:
        """Count the samples missing in the sample index, all tracked topics."""
        return self.gaps.lost

    # ---------------------------------------------------------------- files
    @property
    def closed_files(self) -> list[Path]:
        """Return the storage files closed so far (listed in metadata.yaml)."""
        return [f.path for f in self.writer.files]

    @property
    def file_index(self) -> int:
        """Return the index of the open (or last) storage file; -1 before the first."""
        return len(self.writer.files) - (self.writer.open_file is None)

    def split(self) -> None:
        """
        Close the open file soon (the writer thread does; the next message opens one).

        One request at a time: a split still waiting is not asked for again,
        so a writer slower than the split timer (a slow fsync) lags by one
        file at most instead of falling behind for good.
        """
        with self._cv:
            if self._split_pending:
                return
            self._split_pending = True
            self._queue.append(_SPLIT)
            self._cv.notify()

    def _split(self) -> None:
        """Close the open storage file (writer thread, lock held)."""
        if self.failed or self._closed:
            return
        try:
            if self.writer.open_file is not None:
                self._refresh_offered()
                self._write_loss_record()
            self.writer.split()
        except Exception as exc:  # noqa: BLE001 - a write error, whatever the storage
            self._fail(exc)

    def drain(self, budget_s: float = 1.0, stop=None) -> None:
        """Wait until nothing new arrives for 30 ms (or ``budget_s`` ends, or a 2nd signal)."""
        deadline = time.monotonic() + budget_s
        idle, before = 0, self.received
        while idle < 3 and (stop is None or stop.count < 2) and time.monotonic() < deadline:
            time.sleep(0.01)
            idle = idle + 1 if self.received == before else 0
            before = self.received

    def close(self) -> None:
        """Drain the queue, close the open file, write the final metadata.yaml (idempotent)."""
        self._stop_reader_thread()
        with self._cv:
            self._queue.append(_CLOSE)
            self._stop_writer = True
            self._cv.notify()
        if self._writer.is_alive() and threading.current_thread() is not self._writer:
            self._writer.join()
        with self._lock:
            if not self._closed:          # the writer thread never ran (or died): close here
                self._close()
        atexit.unregister(self.close)

    def _close(self) -> None:
        """Close the bag (writer thread, lock held)."""
        if self._closed:
            return
        self._closed = True
        self.gaps.finish()
        if not self.failed:
            try:
                if self.writer.open_file is not None:
                    self._refresh_offered()
                self._write_loss_record()
                self.writer.close()
            except Exception as exc:  # noqa: BLE001 - a write error of any storage
                self._fail(exc)
        self._path_lock.release()

    def _stop_reader_thread(self) -> None:
        if self._reader.is_alive():
            self._stop_reader = True
            self._wake.trigger_guard_condition()
            self._reader.join()

    def destroy(self) -> None:
        """Close, then remove the subscriptions and the timers from the node."""
        self.close()
        for h in self._handles:
            h.destroy_when_not_in_use()
        self._handles = []
        for timer in (self._timer, self._match_timer):
            if timer is not None:
                self.node.destroy_timer(timer)
        self._timer = self._match_timer = None

    @property
    def closed(self) -> bool:
        return self._closed

    # ---------------------------------------------------------------- QoS
    def _refresh_offered(self) -> None:
        """Add the offered QoS of the publishers now on the graph (caller holds the lock)."""
        for i, spec in enumerate(self.specs):
            seen = self.offered[spec.topic]
            try:
                infos = self.node.get_publishers_info_by_topic(spec.topic)
            except Exception:  # noqa: BLE001 - node being destroyed: keep what we have
                return
            new = False
            me = (self.node.get_name(), self.node.get_namespace())
            for info in infos:
                if (info.node_name, info.node_namespace) == me:
                    continue                    # the recorder node's own /diagnostics
                gid = tuple(info.endpoint_gid)
                if gid not in seen:
                    seen[gid] = _bag_qos(info.qos_profile)
                    new = True
            if new:
                self.writer.set_offered_qos(i, list(seen.values()))

    def _poll_matched(self) -> None:
        """Log a change of the publishers matched per topic (steady-clock timer)."""
        for spec, h, own in zip(self.specs, self._handles, self._own_pubs):
            try:
                count = max(0, h.get_publisher_count() - own)
            except Exception:  # noqa: BLE001 - subscription being destroyed
                return
            if count != self.matched[spec.topic]:
                more = count > self.matched[spec.topic]
                self.matched[spec.topic] = count
                if more:
                    with self._lock:
                        self._refresh_offered()
                self.node.get_logger().info(f'matched {count} publisher(s) on {spec.topic}')


# --------------------------------------------------------------------------- node

def namespace_diagnostics(node):
    """
    Return ``keep(raw)``, true for a ``/diagnostics`` message of ``node``'s namespace.

    ``/diagnostics`` is one topic for every axis, so each axis's recorder would
    hold every axis's statuses.  A message is kept when one of its statuses
    is named in the namespace (``/axis1/...``, diagnostic_updater's
    ``use_fqn`` form) or carries the recorder's ``hardware_id`` (``axis1`` by
    default, as every node of the axis: the plain-name form).  None in the
    root namespace: every status is its own.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from cglp_ros.nodes.common import hardware_id
    namespace = node.get_namespace().rstrip('/')
    if not namespace:
        return None
    prefix, hwid = namespace + '/', hardware_id(node)

    def keep(raw: bytes) -> bool:
        try:
            statuses = deserialize_message(raw, DiagnosticArray).status
        except Exception:  # noqa: BLE001 - a message it cannot read is kept, not judged
            return True
        return any(st.name.startswith(prefix) or st.hardware_id == hwid for st in statuses)
    return keep


def default_bag_path() -> str:
    return datetime.datetime.now().strftime('cglp_bag_%Y%m%d_%H%M%S')


#: Wall-clock period of the recorder's /diagnostics status and of its loss reports.
DIAGNOSTICS_PERIOD_S = 1.0
#: The task name of the recorder's diagnostic status.
DIAG_TASK = 'recording'


class RecorderNode(Node):
    """
    ``recorder``: a node that owns one :class:`BagRecorder` set up from its parameters.

    It reports live: every :data:`DIAGNOSTICS_PERIOD_S` a ``/diagnostics``
    status (OK while nothing is lost, WARN with the samples lost so far,
    ERROR once recording failed), a WARNING in its log for each period in
    which samples were lost, and one ERROR line the moment a write fails.
    ``cglp/recording`` (``diagnostic_msgs/DiagnosticStatus``, reliable,
    transient local) says OK once recording runs and ERROR with the reason
    when it stopped: the controller (``stop_on_recording_failure``) and the
    bringup act on it.
    """

    def __init__(self, node_name: str = 'recorder', **kwargs):
        super().__init__(node_name, **kwargs)
        from rclpy.clock import Clock, ClockType
        from cglp_ros.nodes.common import recording_status_publisher
        v = P.declare_all(self, P.RECORDER)
        self.diag_pub = Q.create_publisher(self, _msg('DiagnosticArray'), T.DIAGNOSTICS, 10)
        self.status_pub = recording_status_publisher(self)
        self._reported_lost = 0
        # the progress paces a lockstep stage (recorder_window): sent on every move, from
        # the writer thread, and again every PROGRESS_PERIOD_S, so a loop held for the
        # recorder never waits on one lost message
        from rosgraph_msgs.msg import Clock as ClockMsg
        self.progress_pub = Q.create_publisher(self, ClockMsg, T.RECORDER_PROGRESS,
                                               T.progress_qos())
        self._pub_progress = raw_publisher(self.progress_pub)
        self.recorder = BagRecorder(
            self, v['bag_path'] or default_bag_path(), v['topics'], storage=v['storage'],
            max_bag_duration=v['max_bag_duration'], max_bag_size=v['max_bag_size'],
            stamp_source=v['stamp_source'], on_failure=self._on_failure,
            skip_own=status_name(self, DIAG_TASK).encode(), on_progress=self._send_progress,
            keep_diagnostics=(None if v['record_all_diagnostics']
                              else namespace_diagnostics(self)))
        self._progress_timer = self.create_timer(
            PROGRESS_PERIOD_S, lambda: self._send_progress(self.recorder.progress_ns),
            clock=Clock(clock_type=ClockType.STEADY_TIME))
        r = self.recorder
        size = f', or at {r.max_bag_size} bytes' if r.max_bag_size else ''
        self.get_logger().info(
            f'recording {len(r.specs)} topic(s) to {r.root} '
            f'({r.storage}, next file every {r.max_bag_duration:g} s{size})')
        self._publish_status()
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _send_progress(self, progress_ns: int | None) -> None:
        """Publish the progress (the writer thread or the timer); never after a failure."""
        if progress_ns is None or self.recorder.failed:
            return
        try:
            self._pub_progress(encode_clock(*divmod(progress_ns, 1_000_000_000)))
        except Exception:  # noqa: BLE001 - the context is shutting down
            pass

    def _on_failure(self, reason: str) -> None:
        """Writer thread: a write failed; say so at once (log, cglp/recording, /diagnostics)."""
        self.get_logger().error(f'recording failed: {reason}')
        self._publish_status()
        self.publish_diagnostics()

    def _publish_status(self) -> None:
        from cglp_ros.nodes.common import ERROR, OK
        r = self.recorder
        st = _msg('DiagnosticStatus')(
            level=ERROR if r.failed else OK, name=status_name(self, DIAG_TASK),
            message=r.failed or f'recording to {r.root}', hardware_id=hardware_id(self))
        self.status_pub.publish(st)

    def loss_summary(self) -> str:
        """Say what was lost so far ('' if nothing)."""
        r = self.recorder
        parts = []
        if r.lost:
            by = ', '.join(f'{t} {n}' for t, n in
                           r.gaps.lost_by_topic([s.topic for s in r.specs]).items())
            parts.append(f'{r.lost} sample(s) lost in {r.gaps.gaps} gap(s) of the sample '
                         f'index k ({by}; largest {r.gaps.largest})')
        if r.dropped:
            parts.append(f'{r.dropped} message(s) dropped: the writer fell behind')
        return '; '.join(parts)

    def publish_diagnostics(self) -> None:
        """Publish the recorder's status; log a WARNING when samples were lost since the last."""
        from cglp_ros.nodes.common import ERROR, OK, WARN
        r = self.recorder
        lost = r.lost + r.dropped
        summary = self.loss_summary()
        if lost > self._reported_lost:
            self.get_logger().warning(
                f'{lost - self._reported_lost} more sample(s) lost; so far {summary}; '
                f'the bag {r.root} is incomplete')
            self._reported_lost = lost
        if r.failed:
            level, message = ERROR, f'recording failed: {r.failed}'
        elif summary:
            level, message = WARN, f'incomplete: {summary}'
        else:
            level, message = OK, f'recording to {r.root}'
        values = {'bag_path': str(r.root), 'messages': r.message_count,
                  'reader_cpu_s': r.reader_cpu_s, 'writer_cpu_s': r.writer_cpu_s,
                  'received': r.received, 'lost_samples': r.lost, 'sample_gaps': r.gaps.gaps,
                  'dropped': r.dropped, 'file': r.file_index}
        try:
            self.diag_pub.publish(diagnostic_array(self, DIAG_TASK, level, message, values))
        except Exception:  # noqa: BLE001 - the context is shutting down
            pass

    def destroy_node(self):
        # destroy, not only close: the subscriptions are raw rcl handles that
        # destroy_node() does not know of, and a live one keeps taking every
        # message of the next run in this process
        from cglp_ros.nodes.common import forget_recorder
        forget_recorder(self)
        self.recorder.destroy()
        return super().destroy_node()


def _msg(name: str):
    from diagnostic_msgs import msg
    return getattr(msg, name)


# --------------------------------------------------------------------------- main

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='recorder', formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Record cglp topics to one rosbag2 bag (rosbags writers, raw CDR).',
        epilog=PARAMETER_HELP)
    table = P.by_name(P.RECORDER)
    parser.add_argument('-o', '--output', metavar='DIR', help='same as -p bag_path:=DIR')
    # default None: "not given", the ROS parameter (its default or -p) decides
    P.add_flag(parser, table['storage'], default=None, help='same as -p storage:=...')
    P.add_flag(parser, table['max_bag_duration'], default=None, metavar='S',
               help='same as -p max_bag_duration:=S')
    P.add_flag(parser, table['max_bag_size'], default=None, metavar='BYTES',
               help='same as -p max_bag_size:=BYTES')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC[=TYPE]',
                        help='same as -p topics:=[...]')
    P.add_flag(parser, table['stamp_source'], default=None,
               help='same as -p stamp_source:=...')
    parser.add_argument('--executor', choices=('events', 'single'), default='events',
                        help='rclpy executor of the timers: events (rclpy.experimental.'
                             'EventsExecutor) or single (SingleThreadedExecutor); the recorded '
                             'messages are taken by a reader thread of their own')
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = build_parser().parse_args(strip_ros_args(argv[1:]))   # --help exits here
    # before rcl reads them: one line naming the file and the key instead of rcl's error
    from cglp_ros.nodes.params_file import check_nodes_params_files
    try:
        check_nodes_params_files(argv, 'recorder', [('recorder', P.RECORDER)])
    except ParameterError as exc:
        return one_line_error('recorder', exc)

    from rclpy.exceptions import ParameterException
    from rclpy.parameter import Parameter

    overrides = []
    if args.output is not None:
        overrides.append(Parameter('bag_path', value=args.output))
    if args.storage is not None:
        overrides.append(Parameter('storage', value=args.storage))
    if args.max_bag_duration is not None:
        overrides.append(Parameter('max_bag_duration', value=float(args.max_bag_duration)))
    if args.max_bag_size is not None:
        overrides.append(Parameter('max_bag_size', value=int(args.max_bag_size)))
    if args.topics is not None:
        overrides.append(Parameter('topics', value=list(args.topics)))
    if args.stamp_source is not None:
        overrides.append(Parameter('stamp_source', value=args.stamp_source))

    node = None
    failed = False
    try:
        with ros_process(argv, (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)) \
                as (context, stop):
            try:
                try:
                    node = RecorderNode(context=context, parameter_overrides=overrides)
                except (ValueError, TypeError, ParameterException) as exc:   # bad parameter
                    return one_line_error('recorder', exc)
                warn_if_discovery_open(node.get_logger())
                executor = make_executor(context, args.executor)
                executor.add_node(node)
                spin_until(executor, stop)
                name = signal.Signals(stop.signum).name
                rec = node.recorder
                node.get_logger().info(f'{name}: draining and closing file {rec.file_index}')
                rec.drain(1.0, stop)
                rec.close()
                node.publish_diagnostics()
                lost = node.loss_summary()
                if rec.failed:
                    node.get_logger().error(f'recording failed: {rec.failed}; '
                                            f'{len(rec.closed_files)} file(s) of {rec.root} '
                                            'are readable')
                    failed = True
                else:
                    node.get_logger().info(
                        f'closed: {rec.message_count} messages in '
                        f'{len(rec.closed_files)} file(s) of {rec.root} (CPU: reader '
                        f'{rec.reader_cpu_s:.2f} s, writer {rec.writer_cpu_s:.2f} s)'
                        + (f'; INCOMPLETE: {lost}' if lost else ''))
            finally:
                if node is not None:
                    node.recorder.close()
                    node.destroy_node()
    except ParameterError as exc:        # unparsable --ros-args
        return one_line_error('recorder', exc)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
