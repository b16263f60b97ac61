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
from cglp_ros.bag.writer import SplitBagWriter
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
        if any(path.iterdir()):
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

class BagRecorder:
    """
    Record topics of ``node`` into one rosbag2 bag at ``bag_path``, file by file.

    Usable in any node/process (one executor): it adds raw subscriptions and a
    steady-clock timer (period ``max_bag_duration``) that closes the open
    storage file to ``node``.  Call :meth:`close` (idempotent, thread-safe;
    also run at interpreter exit) to close the open file and write the final
    metadata.yaml.
    """

    def __init__(self, node, bag_path, topics=DEFAULT_TOPICS, *, storage: str = 'mcap',
                 max_bag_duration: float = DEFAULT_MAX_BAG_DURATION, max_bag_size: int = 0,
                 stamp_source: str = 'receive', qos=None, callback_group=None):
        from rclpy.clock import Clock, ClockType
        from rclpy.event_handler import SubscriptionEventCallbacks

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
        self.qos = T.data_qos() if qos is None else qos

        self._lock = threading.Lock()
        self.writer = SplitBagWriter(
            self.root, storage=self.storage, version=BAG_VERSION, max_bytes=self.max_bag_size,
            custom_data={'cglp.recorder.max_bag_duration': f'{self.max_bag_duration:g}',
                         'cglp.recorder.max_bag_size': str(self.max_bag_size),
                         'cglp.recorder.stamp_source': self.stamp_source})
        for spec in self.specs:
            self.writer.add_topic(spec.topic, spec.msgtype, msgdef=spec.msgdef,
                                  rihs01=spec.rihs01)
        self._closed = False
        self.message_count = 0            # messages written, all files
        self.counts = {s.topic: 0 for s in self.specs}
        self.matched = {s.topic: 0 for s in self.specs}
        # the offered QoS of every publisher seen, per topic: gid -> rosbags Qos
        self.offered: dict[str, dict[tuple, object]] = {s.topic: {} for s in self.specs}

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
        if self.max_bag_duration > 0:
            self._timer = node.create_timer(self.max_bag_duration, self.split,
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
        writer = self.writer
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
                if self._closed:
                    return
                if writer.open_file is None:
                    # a new file's channel records carry the publishers' QoS: look now,
                    # once per file, in case a match event came before the graph had it
                    self._refresh_offered()
                writer.write(index, stamp(raw), raw)
                self.message_count += 1
                counts[topic] += 1
        return callback

    @property
    def closed_files(self) -> list[Path]:
        """Return the storage files closed so far (listed in metadata.yaml)."""
        return [f.path for f in self.writer.files]

    @property
    def file_index(self) -> int:
        """Return the index of the open (or last) storage file; -1 before the first."""
        return len(self.writer.files) - (self.writer.open_file is None)

    def split(self) -> None:
        """Close the open storage file now (the next message opens the next one)."""
        with self._lock:
            if self.writer.open_file is not None:
                self._refresh_offered()
            self.writer.split()

    def close(self) -> None:
        """Close the open file, write the final metadata.yaml and stop recording (idempotent)."""
        with self._lock:
            if not self._closed:
                self._closed = True
                if self.writer.open_file is not None:
                    self._refresh_offered()
                self.writer.close()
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
            for info in infos:
                gid = tuple(info.endpoint_gid)
                if gid not in seen:
                    seen[gid] = _bag_qos(info.qos_profile)
                    new = True
            if new:
                self.writer.set_offered_qos(i, list(seen.values()))

    def _on_matched(self, topic: str, info) -> None:
        self.matched[topic] = info.current_count
        if info.current_count_change > 0:
            with self._lock:
                self._refresh_offered()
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
            max_bag_duration=v['max_bag_duration'], max_bag_size=v['max_bag_size'],
            stamp_source=v['stamp_source'])
        r = self.recorder
        size = f', or at {r.max_bag_size} bytes' if r.max_bag_size else ''
        self.get_logger().info(
            f'recording {len(r.specs)} topic(s) to {r.root} '
            f'({r.storage}, next file every {r.max_bag_duration:g} s{size})')

    def destroy_node(self):
        self.recorder.close()
        return super().destroy_node()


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
                        help='rclpy executor: events (rclpy.experimental.EventsExecutor, '
                             'about 4x the message rate) or single (SingleThreadedExecutor)')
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
                    f'{name}: draining and closing file {node.recorder.file_index}')
                _drain(executor, node.recorder, stop)
                node.recorder.close()
                node.get_logger().info(
                    f'closed: {node.recorder.message_count} messages in '
                    f'{len(node.recorder.closed_files)} file(s) of {node.recorder.root}')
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
