"""The sample protocol shared by the cglp nodes, and a fast codec for its messages.

Lockstep protocol (deterministic, nothing dropped)
---------------------------------------------------
Every message is stamped with the sample time ``k / fs`` (``stamp_ns(k, fs)``),
so the sample index of a message is ``sample_of(sec, nanosec, fs)``.

1. ``stage_sim`` waits until its encoder publisher has ``wait_for_subscribers``
   matched subscriptions and its command subscription a matched publisher (then
   ``start_settle_s`` more), publishes ``/clock`` = 0 and ``/cglp/encoder`` y_0.
2. ``trajectory`` publishes the reference (and feedforward) for samples up to
   ``P`` (``preview_samples``) ahead of the last ``/clock`` it saw; bursts of at
   least ``P/2`` keep its per-sample cost low.
3. ``controller`` buffers references by sample index.  It computes u_k only
   when it holds y_k *and* r_k, then publishes ``/cglp/command`` u_k and
   ``/cglp/error`` e_k (both stamped k).
4. ``stage_sim`` applies u_k only if it is stamped with its current sample k
   (anything else is counted as late/duplicate and ignored), advances one
   sample, publishes ``/clock`` = k+1 and y_{k+1}.  After ``duration`` seconds
   (``N = round(duration fs)`` samples) it stops and reports ``finished``.

All topics are reliable keep-last ``QOS_DEPTH``: the preview ``P`` must stay
well below that depth.  Real-time mode uses the same messages; the stage then
steps on a wall-clock timer holding the last command (see ``cglp_ros.nodes.stage``).

The messages are packed by :mod:`cglp_ros.wire.codec` and stamped by
:mod:`cglp_ros.wire.stamps`.
"""
from __future__ import annotations

import math

import numpy as np
from cglp_core.errors import ParameterError


__all__ = ['strip_ros_args', 'raw_publisher', 'LatencyStats', 'diagnostic_array', 'make_executor',
           'node_main', 'first']

def raw_publisher(publisher):
    """``publish(raw_bytes)`` bound to the rclpy C publisher (skips ~1.5 us of Python checks).

    Falls back to ``publisher.publish`` when rclpy's internals differ.
    """
    inner = getattr(publisher, '_Publisher__publisher', None)
    fn = getattr(inner, 'publish_raw', None)
    return fn if callable(fn) else publisher.publish


def first(values, default=math.nan) -> float:
    """``values[0]`` or ``default`` for an empty array."""
    return values[0] if values else default


# --------------------------------------------------------------------------- stats

class LatencyStats:
    """A ring of the last ``size`` latencies (seconds) with percentiles in microseconds."""

    def __init__(self, size: int = 10_000):
        self._buf = np.zeros(int(size))
        self._n = 0

    def add(self, seconds: float) -> None:
        self._buf[self._n % self._buf.size] = seconds
        self._n += 1

    @property
    def count(self) -> int:
        return self._n

    def percentiles_us(self, qs=(50.0, 99.0)) -> list[float]:
        n = min(self._n, self._buf.size)
        if n == 0:
            return [math.nan for _ in qs]
        return [float(v) * 1e6 for v in np.percentile(self._buf[:n], qs)]

    def clear(self) -> None:
        self._n = 0


# --------------------------------------------------------------------------- node plumbing

OK, WARN, ERROR = b'\x00', b'\x01', b'\x02'


def diagnostic_array(node, name: str, level: bytes, message: str, values: dict,
                     stamp: tuple[int, int] | None = None):
    """A ``diagnostic_msgs/DiagnosticArray`` with one status (values rendered with str)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    arr = DiagnosticArray()
    if stamp is not None:
        arr.header.stamp.sec, arr.header.stamp.nanosec = stamp
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id='cglp')
    status.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    arr.status = [status]
    return arr


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


def make_executor(context=None, kind: str = 'events'):
    """``EventsExecutor`` (default: ~3x the callback rate) or ``SingleThreadedExecutor``.

    ``'events'`` falls back to the ``SingleThreadedExecutor`` with a
    ``RuntimeWarning`` when rclpy has no ``rclpy.experimental.EventsExecutor``
    (Jazzy rclpy before 7.1.4).
    """
    from rclpy.executors import SingleThreadedExecutor
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError as exc:
            import warnings
            warnings.warn(f'rclpy.experimental.EventsExecutor is not available ({exc}); '
                          'using the SingleThreadedExecutor (about 3x slower)', RuntimeWarning,
                          stacklevel=2)
            return SingleThreadedExecutor(context=context)
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ParameterError(f"executor must be 'events' or 'single', got {kind!r}")


def node_main(prog: str, description: str, table, factory, argv=None, extra_args=None,
              epilog_extra: str = '') -> int:
    """``main()`` of one node: ``--help`` without ROS, then spin until SIGINT/SIGTERM.

    ``factory(args, context) -> node``; ``extra_args(parser)`` adds non-ROS
    options.  Parameter errors print one line and exit 2.
    """
    import argparse
    import signal
    import sys
    from cglp_ros import params as P

    argv = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog=prog, description=description, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=P.help_text(table, 'ROS parameters') + epilog_extra
        + '\n\nExample: %s --ros-args --params-file config/cglp.yaml -p NAME:=VALUE' % prog)
    parser.add_argument('--executor', choices=('events', 'single'), default='events',
                        help='rclpy executor (default events: rclpy.experimental.EventsExecutor)')
    if extra_args is not None:
        extra_args(parser)
    args = parser.parse_args(strip_ros_args(argv[1:]))     # --help exits here, before rclpy

    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.signals import SignalHandlerOptions

    stop = []
    previous = {s: signal.signal(s, lambda signum, frame: stop.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.context.Context()
    rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        try:
            node = factory(args, context)
        except (ValueError, TypeError, ParameterException) as exc:
            print(f'{prog}: error: {" ".join(str(exc).split())}', file=sys.stderr)
            return 2
        executor = make_executor(context, args.executor)
        executor.add_node(node)
        # spin in the executor's own loop (no return to Python per event); wake every 0.1 s
        # to look at the signal flag
        from rclpy.task import Future
        never = Future()
        while not stop and context.ok() and not getattr(node, 'exit_requested', False):
            executor.spin_until_future_complete(never, timeout_sec=0.1)
        executor.shutdown(timeout_sec=1.0)
    finally:
        if node is not None:
            try:
                node.close()
            except Exception:  # noqa: BLE001 - best effort on the way out
                pass
            node.destroy_node()
        if context.ok():
            rclpy.shutdown(context=context)
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0


def strip_ros_args(args: list[str]) -> list[str]:
    """Remove ``--ros-args ... [--]`` sections, so argparse sees only the node's own flags.

    Plain list work (rclpy's ``remove_ros_args`` does the same but needs
    rclpy importable): ``--help`` must answer without ROS.
    """
    out, inside = [], False
    for arg in args:
        if arg == '--ros-args':
            inside = True
        elif inside and arg == '--':
            inside = False
        elif not inside:
            out.append(arg)
    return out
