"""``cglp bench --only realtime``: the real-time runner against today's topic-based realtime mode.

Every variant closes the same 10 kHz loop (CgLp-GFORE gamma 0.5, tracking, spyder
emulator, ``DURATION`` s) under the same load: a second Python thread in this
process doing executor-like Python work (short bursts, short sleeps) while the
main thread drains the telemetry ring every 20 ms, as the ``rt_controller``
node does.  Measured one after the other in one run; the machine's load
average at the start is reported with them (``rt_load_avg_1min``).

``rt_runner_missed_fraction``, ``rt_runner_jitter_p99_us``, ``rt_runner_cpu_share``
    the runner as the ``rt_controller`` node runs it by default (engine
    ``numba``: the whole tick loop in one GIL-free compiled function in a
    thread; ``SCHED_FIFO`` priority 50 when the process may, else SCHED_OTHER,
    ``rt_runner_sched_fifo`` says which; no affinity): missed deadlines /
    scheduled deadlines, start-lateness p99 (us), CPU time of the loop thread /
    wall time (1 = one whole CPU).
``rt_runner_other_*``
    the same runner with SCHED_OTHER (what an unprivileged process gets).
``rt_python_thread_*``
    engine ``python`` (a Python thread) with ``sys.setswitchinterval(1e-4)``;
    ``rt_python_thread_fifo_*`` the same with SCHED_FIFO 50 when permitted.
``rt_process_*``
    engine ``python`` in a separate process (``multiprocessing``, spawn),
    accounting and telemetry ring on ``multiprocessing.shared_memory``;
    ``rt_process_fifo_*`` with SCHED_FIFO 50 when permitted.
``rt_topic_missed_fraction``
    today's ``mode:=realtime`` (stage on a 10 kHz timer, every sample over DDS
    twice, in one process): the stage's missed ticks / ticks, as in the
    ``lockstep`` group's ``realtime_missed_fraction``.
``*_jitter_max_us``, ``*_steal_ms``
    the longest start lateness, and the CPU time the hypervisor stole from
    this VM during that variant (``/proc/stat``, 10 ms resolution): a stall
    no scheduling policy inside the VM can prevent.
"""
from __future__ import annotations

import math
import os
import sys
import threading
import time

import numpy as np

DURATION = 2.0
FIFO_PRIORITY = 50


def _signals(duration=None):
    from cglp_core.sim.experiment import ExperimentConfig, experiment_signals
    duration = DURATION if duration is None else duration
    return experiment_signals(ExperimentConfig(test='tracking', duration=duration,
                                               stage='spyder', skip_s=0.0))


def _runner(engine: str, shared=None, fifo_priority=None, clock=None, duration=None):
    from cglp_core.runtime.rt_runner import RealtimeRunner
    from cglp_core.runtime.controller import RuntimeController
    from cglp_core.design import design_from_params
    from stage_sim.hardware import EmulatedStage
    r, u_ff, noise = _signals(duration)
    rc = RuntimeController(design_from_params('cglp-gfore', 0.5))
    hw = EmulatedStage(preset='spyder', initial_position=float(r[0]))
    return RealtimeRunner(rc, hw, r, u_ff, noise, engine=engine, n_ticks=r.size,
                          fifo_priority=fifo_priority, shared=shared, clock=clock)


class _Load:
    """Executor-like Python work in a thread: ~0.3 ms bursts of object churn, short sleeps."""

    def __init__(self):
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='bench load', daemon=True)

    def _run(self):
        while not self._stop.is_set():
            for i in range(300):
                d = {'k': i, 'v': str(i)}
                d.get('k')
            time.sleep(0.0002)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def _steal_ms() -> float:
    """Time the hypervisor took from this VM's CPUs so far (``/proc/stat`` steal), ms."""
    try:
        with open('/proc/stat') as f:
            fields = f.readline().split()
        return float(fields[8]) * 1e3 / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return math.nan


def _figures(prefix: str, st: dict, cpu_share: float) -> dict:
    return {f'{prefix}_missed_fraction': float(st['missed_fraction']),
            f'{prefix}_jitter_p99_us': float(st['jitter_p99_us']),
            f'{prefix}_jitter_max_us': float(st.get('jitter_max_us', math.nan)),
            f'{prefix}_cpu_share': float(cpu_share),
            f'{prefix}_steal_ms': float(st.get('steal_ms', math.nan))}


def _drain_until_done(runner, is_done) -> int:
    rows = 0
    while not is_done():
        time.sleep(0.02)
        rows += runner.ring.drain().shape[0]
    return rows + runner.ring.drain().shape[0]


def thread_variant(engine: str, fifo_priority=None, switch_interval=None) -> dict:
    runner = _runner(engine, fifo_priority=fifo_priority)
    steal0 = _steal_ms()
    old = sys.getswitchinterval()
    if switch_interval is not None:
        sys.setswitchinterval(switch_interval)
    try:
        with _Load():
            runner.start()
            _drain_until_done(runner, lambda: not runner.running)
            runner.join()
    finally:
        sys.setswitchinterval(old)
    runner.stop()
    st = runner.status()
    fifo = runner.policy.get('fifo_priority') is not None
    return dict(st, cpu_share=runner.cpu_share(), sched_fifo=float(fifo),
                steal_ms=_steal_ms() - steal0)


# ---------------------------------------------------------------- separate process
def _shared_layout():
    from cglp_core.runtime.rt_runner import HIST_BINS, N_CTL, N_STATS, TELEMETRY_FIELDS
    return {'ctl': ((N_CTL,), np.int64), 'stats': ((N_STATS,), np.int64),
            'hist': ((HIST_BINS,), np.int64), 'ring': ((1 << 15, len(TELEMETRY_FIELDS)),
                                                      np.float64),
            'ring_index': ((3,), np.int64), 'result': ((2,), np.float64)}


def _attach(names: dict):
    from multiprocessing import shared_memory
    layout = _shared_layout()
    shms, arrays = [], {}
    for key, name in names.items():
        shape, dtype = layout[key]
        shm = shared_memory.SharedMemory(name=name)
        shms.append(shm)
        arrays[key] = np.ndarray(shape, dtype=dtype, buffer=shm.buf)
    return shms, arrays


def _child(names: dict, fifo_priority=None, duration=None) -> None:
    shms, arrays = _attach(names)
    try:
        result = arrays.pop('result')
        runner = _runner('python', shared=arrays, fifo_priority=fifo_priority,
                         duration=duration)
        runner.run()
        result[0] = runner.cpu_share()
        result[1] = 1.0
    finally:
        for shm in shms:
            shm.close()


def process_variant(fifo_priority=None) -> dict:
    import multiprocessing as mp
    from multiprocessing import shared_memory
    from cglp_core.runtime.rt_runner import STAT_NAMES, TelemetryRing, hist_percentile_us
    layout = _shared_layout()
    created, names = [], {}
    try:
        for key, (shape, dtype) in layout.items():
            size = int(np.prod(shape)) * np.dtype(dtype).itemsize
            shm = shared_memory.SharedMemory(create=True, size=size)
            np.ndarray(shape, dtype=dtype, buffer=shm.buf)[...] = 0
            created.append(shm)
            names[key] = shm.name
        shms, arrays = _attach(names)
        ring = TelemetryRing(arrays['ring'].shape[0], arrays['ring'], arrays['ring_index'])
        proc = mp.get_context('spawn').Process(target=_child, args=(names, fifo_priority, DURATION),
                                              daemon=True)
        with _Load():
            steal0 = _steal_ms()
            proc.start()
            rows = 0
            while proc.is_alive() and arrays['result'][1] == 0.0:
                time.sleep(0.02)
                rows += ring.drain().shape[0]
            proc.join(60)
            rows += ring.drain().shape[0]
        st = {name: int(v) for name, v in zip(STAT_NAMES, arrays['stats'])}
        sched = st['scheduled']
        out = {'missed_fraction': st['missed'] / sched if sched else math.nan,
               'jitter_p99_us': hist_percentile_us(arrays['hist'].copy(), 0.99),
               'jitter_max_us': st['max_late_ns'] * 1e-3, 'steal_ms': _steal_ms() - steal0,
               'cpu_share': float(arrays['result'][0]), 'rows': rows, 'ticks': st['ticks']}
        del arrays, ring
        for shm in shms:
            shm.close()
        return out
    finally:
        for shm in created:
            shm.close()
            shm.unlink()


# ---------------------------------------------------------------- topic mode
def topic_variant() -> float:
    from cglp_ros.bench.lockstep import realtime
    return float(realtime(duration=DURATION)['realtime_missed_fraction'])


def run() -> dict:
    out = {'rt_load_avg_1min': os.getloadavg()[0]}
    from cglp_core.runtime.rt_runner import SimulatedClock
    for engine in ('numba', 'python'):             # compile/load every kernel once
        _runner(engine, clock=SimulatedClock()).run()
    st = thread_variant('numba', fifo_priority=FIFO_PRIORITY)
    out.update(_figures('rt_runner', st, st['cpu_share']))
    out['rt_runner_sched_fifo'] = st['sched_fifo']
    st = thread_variant('numba')
    out.update(_figures('rt_runner_other', st, st['cpu_share']))
    st = thread_variant('python', switch_interval=1e-4)
    out.update(_figures('rt_python_thread', st, st['cpu_share']))
    st = thread_variant('python', switch_interval=1e-4, fifo_priority=FIFO_PRIORITY)
    out.update(_figures('rt_python_thread_fifo', st, st['cpu_share']))
    st = process_variant()
    out.update(_figures('rt_process', st, st['cpu_share']))
    st = process_variant(FIFO_PRIORITY)
    out.update(_figures('rt_process_fifo', st, st['cpu_share']))
    out['rt_topic_missed_fraction'] = topic_variant()
    topic = out['rt_topic_missed_fraction']
    out['rt_runner_missed_over_topic'] = (out['rt_runner_missed_fraction'] / topic
                                          if topic > 0 else math.nan)
    out['rt_load_avg_1min_end'] = os.getloadavg()[0]
    return out


if __name__ == '__main__':
    import json
    print(json.dumps(run(), indent=1))
