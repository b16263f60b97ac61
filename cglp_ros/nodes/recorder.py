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
The ``recorder`` node: write cglp topics to rosbag2 bags with ``rosbags``.

Raw CDR from raw subscriptions goes straight into a ``rosbags.rosbag2.Writer``
(:class:`cglp_ros.bag.writer.BagWriter`: mcap chunks carry their CRC; bag
format version 9, which ``ros2 bag`` on Jazzy reads); each connection
carries the message definition and RIHS01 type hash from the rosbags Jazzy
typestore, so ``ros2 bag info/play`` work on every split.

Split layout
    ``bag_path/split_0000/``, ``bag_path/split_0001/``, ... -- each split is its
    own complete rosbag2 bag (``metadata.yaml`` + ``split_NNNN.mcap`` or
    ``.db3``), closed cleanly when a steady-clock (wall-time) timer of period
    ``split_seconds`` ticks.  A new split is opened by the first message after
    a tick, so an idle recorder writes no empty splits.  Wall time, not message
    time, bounds what a SIGKILL can lose: at most the open split, i.e. about
    ``split_seconds`` of recording, however fast a lockstep simulation runs.
    ``cglp analyze bag_path`` reads the parent directory (all splits in order).

Signal handling
    ``rclpy.init(signal_handler_options=NO)``: rclpy installs no handlers, so
    neither KeyboardInterrupt nor ExternalShutdownException can fly out of the
    executor.  Our own SIGINT/SIGTERM/SIGHUP handlers only set a flag; the main
    loop spins with a short timeout, sees the flag, drains what the middleware
    has already delivered, closes the writer (metadata.yaml, mcap summary) in
    ``finally`` and shuts rclpy down.  A second signal skips the drain.

Throughput (2-core dev machine, Python publisher on the same machine): the
subscription callback with the rosbags mcap writer costs ~4 us/message
(~250k msgs/s in-process, ``cglp bench --only analyze``: recorder_write_msgs_per_s);
end to end the rclpy executor dominates: ~22k msgs/s with the EventsExecutor
(default, ``--executor events``), ~7k msgs/s with SingleThreadedExecutor.  A
10 kHz stream of 4-5 topics (40-50k msgs/s) is beyond one Python process on
this machine; reader history (data_qos depth) absorbs bursts only.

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
from cglp_ros.bag.writer import BagWriter
from cglp_ros.nodes.common import (
    make_executor,
    one_line_error,
    ros_process,
    spin_until,
    strip_ros_args,
)
from cglp_ros.params import STAMP_SOURCES, STORAGES
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import decode_stamp
from rclpy.node import Node

DEFAULT_SPLIT_SECONDS = P.by_name(P.RECORDER)['split_seconds'].default
BAG_VERSION = 9                     # rosbag2 metadata version written by Jazzy
SPLIT_FORMAT = 'split_{:04d}'
SPLIT_RE = re.compile(r'^split_(\d{4,})$')
DEFAULT_TOPICS = tuple(T.RECORDED)

_TYPE_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Z][A-Za-z0-9_]*)$')
_INFINITE = (9223372036, 854775807)          # RMW_DURATION_INFINITE as sec, nsec

PARAMETER_HELP = P.help_text(P.RECORDER, 'ROS parameters') + """
Layout: bag_path/split_0000/, split_0001/, ... each a complete rosbag2 bag.
SIGINT/SIGTERM close the open split cleanly; SIGKILL loses only the open split.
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
        return QosTime(*_INFINITE) if ns <= 0 or ns >= 2**63 - 1 else QosTime(*divmod(ns, 10**9))
    return Qos(history=QosHistory[qos.history.name], depth=qos.depth,
               reliability=QosReliability[qos.reliability.name],
               durability=QosDurability[qos.durability.name],
               deadline=t(qos.deadline), lifespan=t(qos.lifespan),
               liveliness=QosLiveliness[qos.liveliness.name],
               liveliness_lease_duration=t(qos.liveliness_lease_duration),
               avoid_ros_namespace_conventions=False)


def check_bag_path(bag_path) -> Path:
    """Check the output directory: absent or empty (rosbags never overwrites)."""
    if not str(bag_path).strip():
        raise RecorderError('bag_path: empty')
    path = Path(bag_path).expanduser()
    if path.exists():
        if not path.is_dir():
            raise RecorderError(f'bag_path: {path} exists and is not a directory')
        if any(path.iterdir()):
            raise RecorderError(f'bag_path: {path} exists and is not empty; not overwriting')
    return path


def check_split_seconds(value) -> float:
    """``split_seconds`` as a float, checked against the schema (RecorderError if not)."""
    reason = P.check_value(P.by_name(P.RECORDER)['split_seconds'], value)
    if reason:
        raise RecorderError(reason)
    return float(value)


def check_choice(name: str, value, choices) -> str:
    if value not in choices:
        raise RecorderError(f'{name}: {value!r} is not one of {", ".join(choices)}')
    return value


# --------------------------------------------------------------------------- core

class BagRecorder:
    """
    Record topics of ``node`` into split rosbag2 bags under ``bag_path``.

    Usable in any node/process (one executor): it adds raw subscriptions and a
    steady-clock split timer to ``node``.  Call :meth:`close` (idempotent,
    thread-safe; also run at interpreter exit) to close the open split.
    """

    def __init__(self, node, bag_path, topics=DEFAULT_TOPICS, *, storage: str = 'mcap',
                 split_seconds: float = DEFAULT_SPLIT_SECONDS, stamp_source: str = 'receive',
                 qos=None, callback_group=None):
        from rclpy.clock import Clock, ClockType
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rosbags.rosbag2 import StoragePlugin

        self.node = node
        self.storage = check_choice('storage', storage, STORAGES)
        self.split_seconds = check_split_seconds(split_seconds)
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
        self.qos = T.data_qos() if qos is None else qos
        self._bag_qos = [_bag_qos(self.qos)]
        self._plugin = StoragePlugin.MCAP if self.storage == 'mcap' else StoragePlugin.SQLITE3
        self.root.mkdir(parents=True, exist_ok=True)

        self._lock = threading.Lock()
        self._writer = None
        self._conns: list = []
        self._closed = False
        self.split_index = -1             # index of the open (or last) split
        self.closed_splits: list[Path] = []
        self.message_count = 0            # messages written, all splits
        self.split_message_count = 0
        self.counts = {s.topic: 0 for s in self.specs}
        self.matched = {s.topic: 0 for s in self.specs}

        use_sim = node.has_parameter('use_sim_time') and node.get_parameter('use_sim_time').value
        if use_sim:
            clock = node.get_clock()
            self._receive_ns = lambda: clock.now().nanoseconds
        else:
            self._receive_ns = time.time_ns

        self._subs = []
        for i, (spec, cls) in enumerate(zip(self.specs, classes)):
            events = SubscriptionEventCallbacks(
                matched=lambda info, topic=spec.topic: self._on_matched(topic, info))
            self._subs.append(node.create_subscription(
                cls, spec.topic, self._make_callback(i), self.qos, raw=True,
                event_callbacks=events, callback_group=callback_group))
        self._timer = None
        if self.split_seconds > 0:
            self._timer = node.create_timer(self.split_seconds, self.split,
                                            callback_group=callback_group,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        # Close on interpreter exit too; unregistered in close() so that the many
        # recorders of one `cglp experiment` do not stay alive until exit.
        atexit.register(self.close)

    # ---------------------------------------------------------------- writing
    def _make_callback(self, index: int):
        lock = self._lock
        counts = self.counts
        topic = self.specs[index].topic
        if self.stamp_source == 'header':
            def stamp(raw):
                sec, nsec = decode_stamp(raw)
                return sec * 1_000_000_000 + nsec
        else:
            receive_ns = self._receive_ns

            def stamp(raw):
                return receive_ns()

        def callback(raw: bytes) -> None:
            with lock:
                writer = self._writer
                if writer is None:
                    if self._closed:
                        return
                    writer = self._open_split()
                writer.write(self._conns[index], stamp(raw), raw)
                self.message_count += 1
                self.split_message_count += 1
                counts[topic] += 1
        return callback

    def _open_split(self):
        self.split_index += 1
        path = self.root / SPLIT_FORMAT.format(self.split_index)
        writer = BagWriter(path, version=BAG_VERSION, storage_plugin=self._plugin)
        writer.set_custom_data('cglp.recorder.split_index', str(self.split_index))
        writer.set_custom_data('cglp.recorder.split_seconds', f'{self.split_seconds:g}')
        writer.set_custom_data('cglp.recorder.stamp_source', self.stamp_source)
        writer.open()
        self._conns = [writer.add_connection(s.topic, s.msgtype, msgdef=s.msgdef,
                                             rihs01=s.rihs01,
                                             offered_qos_profiles=self._bag_qos)
                       for s in self.specs]
        bio = getattr(writer.storage, 'bio', None)   # mcap: put the header on disk now, so a
        if bio is not None:                           # killed split is a readable mcap prefix
            bio.flush()
        self._writer = writer
        self.split_message_count = 0
        return writer

    def _close_split(self) -> None:
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()
            self.closed_splits.append(writer.path)

    def split(self) -> None:
        """Close the open split now (the next message opens a new one)."""
        with self._lock:
            self._close_split()

    def close(self) -> None:
        """Close the open split and stop recording (idempotent)."""
        with self._lock:
            self._closed = True
            self._close_split()
        atexit.unregister(self.close)

    def destroy(self) -> None:
        """Close, then remove the subscriptions and the timer from the node."""
        self.close()
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self._subs = []
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None

    @property
    def closed(self) -> bool:
        return self._closed

    def _on_matched(self, topic: str, info) -> None:
        self.matched[topic] = info.current_count
        self.node.get_logger().info(
            f'matched {info.current_count} publisher(s) on {topic}')


# --------------------------------------------------------------------------- node

def default_bag_path() -> str:
    return datetime.datetime.now().strftime('cglp_bag_%Y%m%d_%H%M%S')


class RecorderNode(Node):
    """``recorder``: a node that owns one :class:`BagRecorder` set up from its parameters."""

    def __init__(self, node_name: str = 'recorder', **kwargs):
        super().__init__(node_name, **kwargs)
        v = P.declare_all(self, P.RECORDER)
        self.recorder = BagRecorder(
            self, v['bag_path'] or default_bag_path(), v['topics'], storage=v['storage'],
            split_seconds=v['split_seconds'], stamp_source=v['stamp_source'])
        self.get_logger().info(
            f'recording {len(self.recorder.specs)} topic(s) to {self.recorder.root} '
            f'({self.recorder.storage}, split every {self.recorder.split_seconds:g} s)')

    def destroy_node(self):
        self.recorder.close()
        return super().destroy_node()


# --------------------------------------------------------------------------- main

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='recorder', formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Record cglp topics to split rosbag2 bags (rosbags writer, raw CDR).',
        epilog=PARAMETER_HELP)
    table = P.by_name(P.RECORDER)
    parser.add_argument('-o', '--output', metavar='DIR', help='same as -p bag_path:=DIR')
    # default None: "not given", the ROS parameter (its default or -p) decides
    P.add_flag(parser, table['storage'], default=None, help='same as -p storage:=...')
    P.add_flag(parser, table['split_seconds'], default=None, metavar='S',
               help='same as -p split_seconds:=S')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC[=TYPE]',
                        help='same as -p topics:=[...]')
    P.add_flag(parser, table['stamp_source'], default=None,
               help='same as -p stamp_source:=...')
    parser.add_argument('--executor', choices=('events', 'single'), default='events',
                        help='rclpy executor: events (rclpy.experimental.EventsExecutor, '
                             'about 4x the message rate) or single (SingleThreadedExecutor)')
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = build_parser().parse_args(strip_ros_args(argv[1:]))   # --help exits here

    from rclpy.exceptions import ParameterException
    from rclpy.parameter import Parameter

    overrides = []
    if args.output is not None:
        overrides.append(Parameter('bag_path', value=args.output))
    if args.storage is not None:
        overrides.append(Parameter('storage', value=args.storage))
    if args.split_seconds is not None:
        overrides.append(Parameter('split_seconds', value=float(args.split_seconds)))
    if args.topics is not None:
        overrides.append(Parameter('topics', value=list(args.topics)))
    if args.stamp_source is not None:
        overrides.append(Parameter('stamp_source', value=args.stamp_source))

    node = None
    try:
        with ros_process(argv, (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)) \
                as (context, stop):
            try:
                try:
                    node = RecorderNode(context=context, parameter_overrides=overrides)
                except (ValueError, TypeError, ParameterException) as exc:   # bad parameter
                    return one_line_error('recorder', exc)
                executor = make_executor(context, args.executor)
                executor.add_node(node)
                spin_until(executor, stop)
                name = signal.Signals(stop.signum).name
                node.get_logger().info(
                    f'{name}: draining and closing split {node.recorder.split_index}')
                _drain(executor, node.recorder, stop)
                node.recorder.close()
                node.get_logger().info(
                    f'closed: {node.recorder.message_count} messages in '
                    f'{len(node.recorder.closed_splits)} split(s) under {node.recorder.root}')
            finally:
                if node is not None:
                    node.recorder.close()
                    node.destroy_node()
    except ParameterError as exc:        # unparsable --ros-args
        return one_line_error('recorder', exc)
    return 0


def _drain(executor, recorder: BagRecorder, stop, budget_s: float = 1.0) -> None:
    """Take what the middleware already holds, until nothing new arrives (or budget/2nd signal)."""
    deadline = time.monotonic() + budget_s
    idle = 0
    while idle < 3 and stop.count < 2 and time.monotonic() < deadline:
        before = recorder.message_count
        executor.spin_once(timeout_sec=0.01)
        idle = idle + 1 if recorder.message_count == before else 0


if __name__ == '__main__':
    sys.exit(main())
