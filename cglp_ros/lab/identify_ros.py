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
Identification over ROS, the ROS-free half: node parameters to a plan, a bag to an FRF.

The ``identifier`` node (:mod:`cglp_ros.nodes.identifier`) plans its
excitation with :func:`setup_from_params` -- :func:`cglp_ros.lab.identify.prepare`,
the offline planner and limit check -- and publishes the settings that
define the plan on ``/diagnostics`` (task :data:`DIAG_TASK`,
:func:`plan_values`).  The recorder keeps them with the command, encoder and
reference topics, so :func:`identify_from_bag` re-plans the same excitation
from the bag alone, checks that the recorded excitation is that plan and
estimates the FRF with :func:`cglp_ros.lab.identify.estimate_record`, the
offline estimator:

* open loop: ``u_k`` from the command topic, ``y_k`` from the encoder topic;
* closed loop: also ``d_k``, the feedforward ``effort[0]`` of the reference
  topic the identifier published (the controller adds it at the plant input),
  and ``H = S_yd / S_ud``.

Samples are matched by stamp (``k = round(stamp fs)``), from the identifier's
first excited sample over the plan's length.  A realtime record may miss
samples: a missing command is the previous one (the stage holds it), a missing
encoder reading is interpolated, and the estimate says how many were filled.
"""
from __future__ import annotations

import math

from cglp_core.errors import InputError, ParameterError
from cglp_ros.lab.identify import estimate_record, IdentificationSetup, prepare
from cglp_ros.wire import topics as T
import numpy as np

__all__ = ['DIAG_TASK', 'stage_limits', 'setup_from_params', 'plan_values',
           'identify_from_bag', 'record_from_bag']

#: ``/diagnostics`` task of the identifier node: its status is named
#: ``"<fully qualified node name>: identification"`` (diagnostic_updater's convention).
DIAG_TASK = 'identification'
#: The stage_sim node's task (``cglp_ros.nodes.stage.DIAG_TASK``, a layer above this
#: one); its end-stop count is read from the bag.
STAGE_DIAG_TASK = 'stage'
#: The diagnostics keys that define the plan (with :func:`_parse` types).
PLAN_KEYS = {'sample_rate_hz': float, 'excitation': str, 'amplitude_v': float,
             'f_min_hz': float, 'f_max_hz': float, 'duration_s': float, 'points': int,
             'seed': int, 'closed_loop': lambda s: s == 'True', 'samples': int}


def stage_limits(values: dict) -> tuple[float, float]:
    """
    Return ``(amplifier limit V, end-stop position m)`` of the identifier's parameters.

    ``amplifier_limit`` / ``end_stop`` when set, else the ``stage_preset``'s
    (:data:`stage_sim.presets.PRESETS`); ``inf`` = none.
    """
    from stage_sim.presets import amplifier_limit, PRESETS
    preset = values['stage_preset']
    saturation = values['amplifier_limit'] or amplifier_limit(preset)
    end_stop = values['end_stop'] or float(PRESETS[preset].get('end_stop', math.inf))
    return float(saturation), float(end_stop)


def setup_from_params(values: dict, start: float | None = None) -> IdentificationSetup:
    """
    Plan and check the identification the ``identifier`` node's parameters ask for.

    Parameters
    ----------
    values : dict
        The node's parameter values (:data:`cglp_ros.params.IDENTIFIER`).
    start : float, optional
        The stage's position at the start, m (default ``initial_position``);
        the end stops are checked at their distance from it.

    Raises
    ------
    ValueError
        A plan that would exceed the amplifier limit or the end stops, or an
        inconsistent setting; the message names the parameter or the limit.

    """
    fs = float(values['sample_rate_hz'])
    if not values['f_min_hz'] < values['f_max_hz']:
        raise ParameterError(f'f_min_hz ({values["f_min_hz"]:g} Hz) must be below f_max_hz '
                             f'({values["f_max_hz"]:g} Hz)')
    if values['f_max_hz'] >= fs / 2:
        raise ParameterError(f'f_max_hz ({values["f_max_hz"]:g} Hz) must be below the Nyquist '
                             f'frequency sample_rate_hz/2 = {fs / 2:g} Hz')
    saturation, end_stop = stage_limits(values)
    start = float(values['initial_position'] if start is None else start)
    distance = end_stop - abs(start)
    if distance <= 0.0:
        raise ParameterError(f'the start position {start:g} m lies at or beyond the end stops '
                             f'+/-{end_stop:g} m (end_stop)')
    try:
        return prepare(fs, values['excitation'], values['amplitude'] or None,
                       2 * math.pi * values['f_min_hz'], 2 * math.pi * values['f_max_hz'],
                       values['duration'], bool(values['closed_loop']),
                       points=int(values['points']), seed=int(values['seed']),
                       saturation=saturation, end_stop=distance)
    except ValueError as exc:
        msg = str(exc)
        for name, param in (('w_min', 'f_min_hz'), ('w_max', 'f_max_hz'),
                            ('amplitude ', 'amplitude '), ('duration ', 'duration ')):
            if msg.startswith(name):
                msg = param + msg[len(name):]
        raise ParameterError(msg) from None


def plan_values(setup: IdentificationSetup, values: dict) -> dict:
    """
    Diagnostics values that define ``setup``'s plan (exact: floats as ``repr``).

    :func:`identify_from_bag` re-plans from them.
    """
    plan = setup.plan
    saturation, end_stop = stage_limits(values)
    return {'sample_rate_hz': repr(float(plan.fs)), 'excitation': plan.kind,
            'amplitude_v': repr(float(plan.amplitude)),
            'f_min_hz': repr(float(values['f_min_hz'])),
            'f_max_hz': repr(float(values['f_max_hz'])),
            'duration_s': repr(float(values['duration'])), 'points': str(int(values['points'])),
            'seed': str(int(values['seed'])), 'closed_loop': str(setup.closed_loop),
            'samples': str(plan.signal.size), 'amplitude_automatic': str(setup.automatic),
            'amplifier_limit_v': repr(saturation), 'end_stop_m': repr(end_stop),
            'predicted_peak_position_m': repr(setup.predicted['position_m']),
            'predicted_peak_command_v': repr(setup.predicted['command_v'])}


def _parse(values: dict, where: str) -> dict:
    out = {}
    for key, conv in PLAN_KEYS.items():
        if key not in values:
            raise InputError(f'{where}: the {DIAG_TASK!r} status has no {key!r}')
        out[key] = conv(values[key])
    return out


def _task_status(statuses: dict, task: str, path,
                 namespace: str | None = None) -> tuple[str, dict] | None:
    """
    Find the one status of ``task`` (named ``"<node>: <task>"``) among ``statuses``.

    ``namespace`` (``'/axis1'``, ``''`` for the root) keeps only the nodes
    directly in it: ``/diagnostics`` is shared by every axis.  Several nodes
    with that task there is an error naming them.
    """
    from cglp_ros.bag.names import in_namespace
    names = sorted(name for name in statuses
                   if name.endswith(f': {task}') and in_namespace(name, namespace))
    if len(names) > 1:
        raise InputError(f'{path}: {len(names)} nodes report {task!r} ({", ".join(names)}): '
                         f'record one axis per bag')
    return (names[0], statuses[names[0]]) if names else None


def _statuses(path) -> dict:
    """Return the last ``/diagnostics`` values of each status name in the bag."""
    from cglp_ros.bag.reader import check_contents, open_bag
    from cglp_ros.bag.sinks import RawSink
    sink = RawSink()
    contents = open_bag(path).read({T.DIAGNOSTICS: sink})
    check_contents(contents, recover=True)
    last: dict = {}
    if not len(sink):
        return last
    for msg in sink.messages():
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            last.setdefault(status.name, {}).update(values)
    return last


def _by_sample(signal, fs: float, k0: int, n: int, what: str, hold: bool):
    """``values[k0 .. k0 + n - 1]`` by stamp; missing samples filled, counted."""
    k = signal.samples(fs) - k0
    inside = (k >= 0) & (k < n)
    out = np.full(n, np.nan)
    out[k[inside]] = signal.values[inside]
    missing = int(np.count_nonzero(np.isnan(out)))
    if missing == n:
        raise InputError(f'no {what} samples in the identification record (samples {k0} to '
                         f'{k0 + n - 1})')
    if missing:
        known = np.flatnonzero(~np.isnan(out))
        if hold:
            idx = np.maximum.accumulate(np.where(np.isnan(out), -1, np.arange(n)))
            out = np.where(idx >= 0, out[np.maximum(idx, 0)], out[known[0]])
        else:
            out = np.interp(np.arange(n), known, out[known])
    return out, missing


def record_from_bag(path, encoder_topic: str = T.ENCODER, command_topic: str = T.COMMAND,
                    reference_topic: str = T.REFERENCE) -> dict:
    """
    Read an identification record: the plan settings and the aligned arrays.

    Returns
    -------
    dict
        ``settings`` (the plan, :data:`PLAN_KEYS`), ``first_sample``,
        ``command``, ``position``, ``excitation`` (None in open loop),
        ``missing`` (samples filled per signal), ``end_stop_hits`` (the
        stage's count, 0 if the bag has no stage status).

    Raises
    ------
    cglp_ros.bag.errors.BagError, InputError
        Not a bag, a topic missing, no identifier status, no samples.

    """
    from cglp_ros.bag.reader import open_bag
    statuses = _statuses(path)
    found = _task_status(statuses, DIAG_TASK, path)
    if found is None:
        raise InputError(f'{path}: no {DIAG_TASK!r} status on {T.DIAGNOSTICS}: not a record '
                         f'of the identifier node (the recorder must record {T.DIAGNOSTICS})')
    name, status = found
    if status.get('state') == 'refused':
        raise InputError(f'{path}: the identifier refused to excite the stage: '
                         f'{status.get("refused") or "see its log"}')
    # the stage of this identifier's axis (/diagnostics carries every axis)
    fqn = name[:-len(f': {DIAG_TASK}')]
    namespace = fqn.rsplit('/', 1)[0] if fqn.startswith('/') else None
    settings = _parse(status, str(path))
    if 'first_sample' not in status:
        raise InputError(f'{path}: the identifier never started exciting the stage (its '
                         f'status: {status.get("state", "unknown")})')
    k0 = int(status['first_sample'])
    fs = settings['sample_rate_hz']
    n = settings['samples']
    bag = open_bag(path)
    command, miss_u = _by_sample(bag.signal(command_topic, 'effort[0]', recover=True), fs, k0,
                                 n, f'command ({command_topic})', hold=True)
    position, miss_y = _by_sample(bag.signal(encoder_topic, 'position[0]', recover=True), fs,
                                  k0, n, f'encoder ({encoder_topic})', hold=False)
    excitation, miss_d = None, 0
    if settings['closed_loop']:
        excitation, miss_d = _by_sample(bag.signal(reference_topic, 'effort[0]', recover=True),
                                        fs, k0, n, f'feedforward ({reference_topic})',
                                        hold=True)
    stage = _task_status(statuses, STAGE_DIAG_TASK, path, namespace)
    hits = stage[1].get('end_stop_hits', '0') if stage else '0'
    return {'settings': settings, 'first_sample': k0, 'command': command,
            'position': position, 'excitation': excitation,
            'missing': {'command': miss_u, 'encoder': miss_y, 'excitation': miss_d},
            'end_stop_hits': int(hits) if hits.isdigit() else 0,
            'amplifier_limit_v': float(status.get('amplifier_limit_v', 'inf'))}


def identify_from_bag(path, encoder_topic: str = T.ENCODER, command_topic: str = T.COMMAND,
                      reference_topic: str = T.REFERENCE):
    """
    Estimate the FRF from an ``identifier`` run recorded by the recorder.

    Re-plans the excitation from the identifier's settings (no limit check:
    the record exists), checks that the recorded excitation (the command in
    open loop, the feedforward in closed loop) is the plan's, and estimates
    as offline (:func:`cglp_ros.lab.identify.estimate_record`).

    Returns
    -------
    cglp_core.model.frf_data.FRFData
        ``info`` as offline, plus ``bag``, ``first_sample`` and ``missing``.

    Raises
    ------
    cglp_ros.bag.errors.BagError, InputError
        As :func:`record_from_bag`, or a recorded excitation that is not the
        plan's (another run's bag, or samples lost beyond repair).

    """
    rec = record_from_bag(path, encoder_topic, command_topic, reference_topic)
    s = rec['settings']
    setup = prepare(s['sample_rate_hz'], s['excitation'], s['amplitude_v'],
                    2 * math.pi * s['f_min_hz'], 2 * math.pi * s['f_max_hz'], s['duration_s'],
                    s['closed_loop'], points=s['points'], seed=s['seed'], check=False)
    planned = setup.plan.signal
    recorded = rec['excitation'] if s['closed_loop'] else rec['command']
    if recorded.size != planned.size:
        raise InputError(f'{path}: {recorded.size} recorded samples, the plan has '
                         f'{planned.size}')
    deviation = float(np.max(np.abs(recorded - planned)))
    # the node publishes the plan's samples, the planner is deterministic: equal to rounding
    tolerance = 1e-9 * setup.plan.amplitude
    if deviation > tolerance and not any(rec['missing'].values()):
        raise InputError(f"{path}: the recorded excitation differs from the identifier's plan "
                         f"by up to {deviation:.3g} V: not this plan's record")
    warnings = [f'{count} {what} sample(s) missing from the bag, filled (the estimate is '
                f'biased)' for what, count in rec['missing'].items() if count]
    frf = estimate_record(setup, rec['command'], rec['position'], rec['excitation'],
                          saturation=rec['amplifier_limit_v'],
                          end_stop_hits=rec['end_stop_hits'], warnings=warnings)
    frf.source = f'{frf.source} (ROS bag)'
    frf.info.update(bag=str(path), first_sample=rec['first_sample'], missing=rec['missing'])
    return frf
