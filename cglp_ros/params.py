"""Every ROS parameter of the cglp nodes: descriptor, default, range and validation.

One table per node (ros2_controllers / generate_parameter_library style): each
:class:`Param` gives the ROS ``ParameterDescriptor`` (type, description,
``FloatingPointRange``/``IntegerRange``, ``read_only``, allowed choices in
``additional_constraints``) and the checks rclpy cannot express (choices,
cross-parameter rules).  Nodes call :func:`declare_all` once and use
:func:`check_update` from their ``add_on_set_parameters_callback`` so that a
rejected set answers ``SetParametersResult(successful=False, reason=...)`` with
a reason naming the parameter and its allowed range, and changes nothing.

``config/cglp.yaml`` documents the same defaults; :func:`help_text` renders a
table for ``--help``.  Parameters with the same name in several nodes (e.g.
``sample_rate_hz``, ``mode``, ``duration``) mean the same thing everywhere, so
one ``-p name:=value`` for a whole bringup process is consistent.

Units are SI (m, s, V, Hz) unless the name says otherwise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from cglp_core.errors import ParameterError

__all__ = ['Param', 'COMMON', 'CONTROLLER', 'STAGE', 'TRAJECTORY', 'ELEMENTS', 'ANTI_WINDUP',
           'MODES', 'TESTS', 'PRESETS', 'SCALE_RULES', 'ParamError', 'declare_all',
           'check_value', 'check_update', 'cross_check', 'command_limits', 'help_text',
           'values']

ELEMENTS = ('linear', 'ri', 'cglp-gfore', 'cglp-gsore')
ANTI_WINDUP = ('conditional', 'back-calculation', 'none')
MODES = ('lockstep', 'realtime')
TESTS = ('tracking', 'precision')
PRESETS = ('nominal', 'spyder')
GOALS = ('tracking', 'bandwidth')
DISCRETIZATIONS = ('tustin', 'zoh')
BACKENDS = ('auto', 'numba', 'python')
INTEGRATORS = ('auto', 'zoh', 'rk4')
INT_MAX = 2 ** 31 - 1
SCALE_RULES = ('paper', 'margin')   # cglp_core.design.SCALE_RULES (checked by a test)
U_LIMIT_DEFAULT = 200.0             # cglp_core.runtime.divergence.U_LIMIT_DEFAULT (checked by a test)


class ParamError(ParameterError):
    """A ROS parameter value out of range; the message names it and the range."""


@dataclass(frozen=True)
class Param:
    """One ROS parameter.

    ``lo``/``hi`` are inclusive bounds (rclpy's range semantics); ``lo_open``
    excludes ``lo`` (checked here, since ROS ranges are closed).  ``choices``
    restricts a string.  ``read_only`` parameters are fixed for the life of the
    node (rclpy refuses to set them in every lifecycle state): restart the node
    with new values (``-p`` or a parameters file) to change them.
    """

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: Sequence[str] | None = None
    read_only: bool = False
    unit: str = ''
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)

    @property
    def kind(self) -> str:
        if isinstance(self.default, bool):
            return 'bool'
        if isinstance(self.default, int):
            return 'int'
        if isinstance(self.default, float):
            return 'double'
        if isinstance(self.default, str):
            return 'string'
        if isinstance(self.default, (list, tuple)):
            return 'string_array'
        raise TypeError(f'{self.name}: unsupported default {self.default!r}')

    def range_text(self) -> str:
        if self.choices:
            return ' | '.join(self.choices)
        if self.lo is None and self.hi is None:
            return ''
        lo = '-inf' if self.lo is None else f'{self.lo:g}'
        hi = 'inf' if self.hi is None else f'{self.hi:g}'
        return f'{"(" if self.lo_open else "["}{lo}, {hi}]'

    def descriptor(self):
        from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                        ParameterType)
        types = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
                 'double': ParameterType.PARAMETER_DOUBLE,
                 'string': ParameterType.PARAMETER_STRING,
                 'string_array': ParameterType.PARAMETER_STRING_ARRAY}
        unit = f' [{self.unit}]' if self.unit else ''
        d = ParameterDescriptor(name=self.name, type=types[self.kind],
                                description=self.description + unit, read_only=self.read_only)
        if self.choices:
            d.additional_constraints = 'one of: ' + ', '.join(self.choices)
        elif self.lo_open:
            d.additional_constraints = f'{self.name} > {self.lo:g}'
        lo = -math.inf if self.lo is None else self.lo
        hi = math.inf if self.hi is None else self.hi
        if self.kind == 'double' and (self.lo is not None or self.hi is not None):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                         step=0.0)]
        elif self.kind == 'int' and (self.lo is not None or self.hi is not None):
            d.integer_range = [IntegerRange(from_value=int(max(lo, -2 ** 63)),
                                            to_value=int(min(hi, 2 ** 63 - 1)), step=1)]
        return d


def check_value(p: Param, value) -> str | None:
    """Why ``value`` is not allowed for ``p`` (None when it is)."""
    kind = p.kind
    rng = p.range_text()
    if kind == 'double':
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f'{p.name} must be a number in {rng}, got {value!r}'
        v = float(value)
        if math.isnan(v):
            return f'{p.name} must be a number in {rng}, got NaN'
        lo = -math.inf if p.lo is None else p.lo
        hi = math.inf if p.hi is None else p.hi
        if v < lo or v > hi or (p.lo_open and v <= lo):
            return f'{p.name} = {v:g} is out of range {rng}{" " + p.unit if p.unit else ""}'
    elif kind == 'int':
        if isinstance(value, bool) or not isinstance(value, int):
            return f'{p.name} must be an integer in {rng}, got {value!r}'
        lo = -math.inf if p.lo is None else p.lo
        hi = math.inf if p.hi is None else p.hi
        if value < lo or value > hi or (p.lo_open and value <= lo):
            return f'{p.name} = {value} is out of range {rng}'
    elif kind == 'bool':
        if not isinstance(value, bool):
            return f'{p.name} must be true or false, got {value!r}'
    elif kind == 'string':
        if not isinstance(value, str):
            return f'{p.name} must be a string, got {value!r}'
        if p.choices and value not in p.choices:
            return f'{p.name} = {value!r} is not one of {", ".join(p.choices)}'
    if p.check is not None:
        return p.check(value)
    return None


# --------------------------------------------------------------------------- tables

def _p(*args, **kwargs) -> Param:
    return Param(*args, **kwargs)


COMMON = (
    _p('sample_rate_hz', 10000.0, 'sample (control) rate fs; stamps are k/fs', 1.0, 1e6,
       read_only=True, unit='Hz'),
    _p('mode', 'lockstep', 'lockstep: the stage advances when u_k arrives (deterministic); '
       'realtime: the stage steps on a wall-clock timer holding the last command',
       choices=MODES, read_only=True),
    _p('diagnostics_period_s', 1.0, 'wall-clock period of /diagnostics (faults are also '
       'reported when they happen)', 0.01, 3600.0, read_only=True, unit='s'),
)

CONTROLLER = COMMON + (
    _p('autostart', True, 'configure and activate at start-up (so a plain ros2 run closes '
       'the loop); false: wait for lifecycle transitions', read_only=True),
    _p('element', 'cglp-gfore', 'controller family (reset element of the PID)',
       choices=ELEMENTS, read_only=True),
    _p('gamma', 0.5, 'reset value of the reset element; may change while running (redesign, '
       'bumpless switch at the next sample); -1 is refused for CgLp (alpha unbounded)',
       -1.0, 1.0),
    _p('beta', 1.0, 'damping of the second-order CgLp (GSORE)', 0.0, 10.0, lo_open=True,
       read_only=True),
    _p('wc_hz', 100.0, 'reference-design crossover frequency', 0.0, 5000.0, lo_open=True,
       read_only=True, unit='Hz'),
    _p('pm_deg', 0.0, 'reference-design phase margin; 0 = use ref_scale instead', 0.0, 89.0,
       read_only=True, unit='deg'),
    _p('ref_scale', 2.9, 'lead-lag scale a of the reference linear PID (wd = wc/a, '
       'wt = a wc), used when pm_deg = 0', 1.0, 100.0, lo_open=True, read_only=True),
    _p('wr_ratio', 1.0, 'CgLp corner wr / wc', 0.0, 100.0, lo_open=True, read_only=True),
    _p('wf_ratio', 10.0, 'CgLp lead pole wf / wc (must exceed wr_ratio)', 0.0, 1000.0,
       lo_open=True, read_only=True),
    _p('goal', 'tracking', 'design procedure: tracking = same bandwidth and phase margin as '
       'the reference; bandwidth = more bandwidth at the same precision', choices=GOALS,
       read_only=True),
    _p('discretization', 'tustin', 'discretization of the linear dynamics',
       choices=DISCRETIZATIONS, read_only=True),
    _p('prewarp', False, 'prewarp the Tustin discretization at wc', read_only=True),
    _p('backend', 'auto', 'step kernel: auto (numba when available), numba or python',
       choices=BACKENDS, read_only=True),
    _p('scale_rule', 'paper', 'lead-lag scale rule: paper = SPEC step 5 as the seed paper '
       '(gamma = 1 gives the reference scale for every element); margin = meet the '
       'reference phase margin exactly', choices=SCALE_RULES, read_only=True),
    _p('amplifier_limit', 0.0, "the stage amplifier's limit, the default of u_min/u_max; "
       'bringup and the launch file set it from the stage (stage_sim saturation); 0 = none',
       0.0, 1e6, read_only=True, unit='V'),
    _p('u_min', 0.0, 'lower command limit (output saturation); 0 = -amplifier_limit',
       -1e6, 0.0, read_only=True, unit='V'),
    _p('u_max', 0.0, 'upper command limit (output saturation); 0 = +amplifier_limit',
       0.0, 1e6, read_only=True, unit='V'),
    _p('anti_windup', 'conditional', 'integrator anti-windup at saturation',
       choices=ANTI_WINDUP, read_only=True),
    _p('aw_gain', 0.0, 'back-calculation gain; 0 = the runtime default', 0.0, 1e9,
       read_only=True, unit='1/s'),
    _p('e_limit', 1e-3, 'divergence: |e| beyond this for divergence_hold_samples samples '
       'stops the loop (0 V, lifecycle inactive)', 0.0, 1.0, lo_open=True, unit='m'),
    _p('u_limit', U_LIMIT_DEFAULT, 'divergence: |u| (before saturation) beyond this for '
       'divergence_hold_samples samples stops the loop', 0.0, 1e6, lo_open=True, unit='V'),
    _p('divergence_hold_samples', 100, 'consecutive samples beyond a limit that count as '
       'divergence', 1, INT_MAX),
    _p('noise_amplitude', 0.0, 'precision test: uniform noise in [-a, a] added to the '
       'measured position fed back (cglp_core.sim.simulate.measurement_noise, indexed by the '
       'sample k); 0 = none', 0.0, 1e-3, read_only=True, unit='m'),
    _p('noise_seed', 0, 'seed of the injected measurement noise', 0, INT_MAX, read_only=True),
    _p('duration', 0.0, 'lockstep: the run ends after round(duration fs) samples (no stall is '
       'reported after the last one); 0 = unlimited', 0.0, 1e6, read_only=True, unit='s'),
    _p('stall_timeout_factor', 10.0, 'realtime: no encoder sample or reference for this many '
       'sample periods = stalled input: hold 0 V and report', 1.0, 1e6),
    _p('lockstep_stall_timeout_s', 1.0, 'lockstep: wall time without the input the loop waits '
       'for before it is a stall (sample time does not advance while waiting, so a wall-clock '
       'limit of a few sample periods would fire on scheduling jitter)', 0.001, 3600.0,
       unit='s'),
)

STAGE = COMMON + (
    _p('preset', 'spyder', 'stage_sim preset: nominal = the identified linear model only; '
       'spyder = with the documented real effects. Each effect parameter below defaults to '
       "the preset's value", choices=PRESETS, read_only=True),
    _p('initial_position', -0.5e-3, 'start at rest here (the tracking trajectory starts at '
       '-amplitude)', -0.1, 0.1, read_only=True, unit='m'),
    _p('duration', 0.0, 'lockstep: stop after round(duration fs) samples (0 = run until '
       'stopped)', 0.0, 1e6, read_only=True, unit='s'),
    _p('wait_for_subscribers', 1, 'start once the encoder has this many matched subscribers '
       '(controller, recorder, ...), the command a publisher and /clock a subscriber (the '
       'trajectory); 0 = start at once', 0, 1000, read_only=True),
    _p('start_settle_s', 0.2, 'extra wait after the subscribers matched (discovery of the '
       'other endpoints)', 0.0, 60.0, read_only=True, unit='s'),
    _p('autostart', True, 'start by itself once the subscribers matched; false: an in-process '
       'owner calls start()', read_only=True),
    _p('publish_clock', True, 'publish /clock (rosgraph_msgs/Clock) with the sample time',
       read_only=True),
    _p('clock_every', 1, '/clock once every this many samples (1 = every sample; the '
       'trajectory paces its preview on it, so keep it below preview_samples/2)', 1, 100000,
       read_only=True, unit='samples'),
    _p('stall_timeout_factor', 10.0, 'realtime: no command for this many sample periods = '
       'stalled controller: hold 0 V and report', 1.0, 1e6),
    # physical effects (StageConfig); defaults replaced by the preset's values
    _p('hardening', 0.0, 'flexure hardening c in k x (1 + c (x/hardening_ref)^2)', 0.0, 1.0,
       read_only=True),
    _p('hardening_ref', 0.5e-3, 'deflection at which the secant stiffness is (1 + c) k',
       0.0, 0.1, lo_open=True, read_only=True, unit='m'),
    _p('mode_frequency', 0.0, 'collocated second mode resonance; 0 = none, else [100, fs/2]',
       0.0, 5e5, read_only=True, unit='Hz'),
    _p('mode_damping', 0.02, 'damping ratio of the second mode', 0.0, 1.0, lo_open=True,
       read_only=True),
    _p('mode_mass_ratio', 0.2, 'second-mode mass over the total mass', 0.0, 0.9,
       lo_open=True, read_only=True),
    _p('quantization', 0.0, 'encoder resolution; 0 = none', 0.0, 1e-3, read_only=True,
       unit='m'),
    _p('saturation', 0.0, 'amplifier limit; 0 = none', 0.0, 1e6, read_only=True, unit='V'),
    _p('end_stop', 0.0, 'end stops at +/-end_stop; 0 = none', 0.0, 1.0, read_only=True,
       unit='m'),
    _p('delay', 0, 'measurement transport delay', 0, 10000, read_only=True, unit='samples'),
    _p('encoder_noise', 0.0, 'uniform encoder noise half-width (in the stage, unlike the '
       "controller's injected noise_amplitude)", 0.0, 1e-3, read_only=True, unit='m'),
    _p('encoder_noise_seed', 0, 'seed of the encoder noise', 0, INT_MAX, read_only=True),
    _p('substeps', 10, 'RK4 substeps per sample (non-linear dynamics)', 10, 1000,
       read_only=True),
    _p('integrator', 'auto', 'auto: exact ZOH when linear, else RK4', choices=INTEGRATORS,
       read_only=True),
)

TRAJECTORY = COMMON + (
    _p('test', 'tracking', 'tracking = fourth-order triangle reference with model '
       'feedforward; precision = zero reference', choices=TESTS, read_only=True),
    _p('duration', 2.0, 'length of the trajectory; afterwards the last value is held',
       0.0, 1e6, lo_open=True, read_only=True, unit='s'),
    _p('amplitude', 0.5e-3, 'triangle amplitude (peak-to-peak = 2 amplitude)', 0.0, 0.1,
       lo_open=True, read_only=True, unit='m'),
    _p('period', 0.0, 'triangle period; 0 = the experiment default', 0.0, 1e4,
       read_only=True, unit='s'),
    _p('preview_samples', 200, 'publish up to this many samples ahead of the stage /clock '
       '(well below the QoS depth 1000)', 1, 800, read_only=True, unit='samples'),
    _p('wait_for_subscribers', 1, 'start once the reference has this many matched '
       'subscribers', 0, 1000, read_only=True),
    _p('start_settle_s', 0.2, 'extra wait after the subscribers matched', 0.0, 60.0,
       read_only=True, unit='s'),
)


def by_name(table) -> dict[str, Param]:
    return {p.name: p for p in table}


# --------------------------------------------------------------------------- cross checks

def cross_check(table, values: dict) -> str | None:
    """Rules between parameters of one node (None when consistent)."""
    names = by_name(table)
    if 'u_min' in names:
        u_min, u_max = command_limits(values)
        if not u_min < u_max:
            return (f'u_min ({u_min:g} V) must be below u_max ({u_max:g} V) (0 means '
                    f'-/+amplifier_limit, {values["amplifier_limit"]:g} V; 0 = none)')
        if values['element'].startswith('cglp') and values['gamma'] <= -1.0:
            return ('gamma = -1 makes the CgLp corner shift alpha unbounded; gamma must be in '
                    '(-1, 1] for cglp-gfore and cglp-gsore')
        if values['wf_ratio'] <= values['wr_ratio']:
            return (f'wf_ratio ({values["wf_ratio"]:g}) must exceed wr_ratio '
                    f'({values["wr_ratio"]:g})')
        if values['wc_hz'] >= values['sample_rate_hz'] / 2:
            return (f'wc_hz ({values["wc_hz"]:g} Hz) must be below the Nyquist frequency '
                    f'sample_rate_hz/2 = {values["sample_rate_hz"] / 2:g} Hz')
    if 'mode_frequency' in names:
        f = values['mode_frequency']
        nyq = values['sample_rate_hz'] / 2
        if f != 0.0 and not 100.0 <= f <= nyq:
            return (f'mode_frequency = {f:g} Hz must be 0 (none) or in [100, fs/2 = {nyq:g}] Hz')
        lim = values['end_stop']
        if lim > 0 and abs(values['initial_position']) > lim:
            return (f'initial_position = {values["initial_position"]:g} m lies beyond the end '
                    f'stops +/-{lim:g} m')
    return None


def command_limits(values: dict) -> tuple[float, float]:
    """The controller's ``(u_min, u_max)`` in V: as set, else from ``amplifier_limit``.

    0 means "not set": the limit is then the amplifier's, and no limit at all when
    ``amplifier_limit`` is 0 too (the ``nominal`` stage).
    """
    amp = values['amplifier_limit'] or math.inf
    u_min = values['u_min'] or -amp
    u_max = values['u_max'] or amp
    return float(u_min), float(u_max)


# --------------------------------------------------------------------------- stage presets

#: stage_sim parameter name -> StageConfig field
_FIELDS = {
    'hardening': 'hardening', 'hardening_ref': 'hardening_ref',
    'mode_frequency': 'mode_frequency', 'mode_damping': 'mode_damping',
    'mode_mass_ratio': 'mode_mass_ratio', 'quantization': 'quantization',
    'saturation': 'saturation', 'end_stop': 'end_stop', 'delay': 'delay',
    'encoder_noise': 'noise_amplitude', 'encoder_noise_seed': 'noise_seed',
    'substeps': 'substeps', 'integrator': 'method',
}
_ZERO_IS_INF = ('saturation', 'end_stop')


def preset_defaults(preset: str) -> dict:
    """ROS parameter values equal to ``preset`` (StageConfig defaults + the preset)."""
    from stage_sim.physics import StageConfig
    from stage_sim.presets import PRESETS
    if preset not in PRESETS:
        raise ParamError(f'preset = {preset!r} is not one of {", ".join(PRESETS)}')
    cfg = {f: getattr(StageConfig(), f) for f in _FIELDS.values()}
    cfg.update(PRESETS[preset])
    out = {}
    for ros, name in _FIELDS.items():
        v = cfg[name]
        if ros in _ZERO_IS_INF and math.isinf(v):
            v = 0.0
        out[ros] = type(by_name(STAGE)[ros].default)(v)
    return out


def stage_from_params(values: dict):
    """``make_stage`` from the node's parameter values."""
    from stage_sim.physics import make_stage
    overrides = {}
    for ros, name in _FIELDS.items():
        v = values[ros]
        if ros in _ZERO_IS_INF and v == 0.0:
            v = math.inf
        overrides[name] = v
    return make_stage(values['preset'], values['sample_rate_hz'], **overrides)


# --------------------------------------------------------------------------- node glue

def declare_all(node, table, defaults: dict | None = None) -> dict:
    """Declare every parameter of ``table`` on ``node``; return the values.

    ``defaults`` replaces table defaults (e.g. a stage preset's values).
    Overrides from ``--params-file`` / ``-p`` are applied by rclpy; values
    outside a descriptor range raise rclpy's ``InvalidParameterValueException``
    and other violations :class:`ParamError`, both naming the parameter.
    """
    defaults = defaults or {}
    for p in table:
        if not node.has_parameter(p.name):
            node.declare_parameter(p.name, defaults.get(p.name, p.default), p.descriptor())
    vals = values(node, table)
    for p in table:
        reason = check_value(p, vals[p.name])
        if reason:
            raise ParamError(reason)
    reason = cross_check(table, vals)
    if reason:
        raise ParamError(reason)
    return vals


def values(node, table) -> dict:
    return {p.name: node.get_parameter(p.name).value for p in table}


def check_update(table, current: dict, parameters) -> tuple[dict, str | None]:
    """Validate a set request against ``table``: ``(new values, reason or None)``.

    Only parameters of ``table`` are checked (others, e.g. ``use_sim_time``,
    pass).  Read-only parameters are refused by rclpy before this runs.
    """
    names = by_name(table)
    new = dict(current)
    for param in parameters:
        p = names.get(param.name)
        if p is None:
            continue
        reason = check_value(p, param.value)
        if reason:
            return current, reason
        new[param.name] = param.value
    reason = cross_check(table, new)
    if reason:
        return current, reason
    return new, None


def help_text(table, title: str) -> str:
    """Parameter table for ``--help`` epilogs."""
    lines = [f'{title} (--ros-args -p NAME:=VALUE or --params-file FILE):']
    for p in table:
        rng = p.range_text()
        ro = '' if not p.read_only else ', read-only'
        unit = f' {p.unit}' if p.unit else ''
        lines.append(f'  {p.name} ({p.kind}, default {p.default!r}{unit}'
                     f'{", " + rng if rng else ""}{ro})')
        lines.append(f'      {p.description}')
    return '\n'.join(lines)


def markdown_table(table) -> str:
    """The same as a Markdown table (README)."""
    rows = ['| parameter | type | default | range | dynamic | meaning |',
            '|---|---|---|---|---|---|']
    def cell(text: str) -> str:
        # Choice lists are written "a | b"; a bare pipe would split the table cell.
        return text.replace('|', '\\|')

    for p in table:
        unit = f' {p.unit}' if p.unit else ''
        rows.append(f'| `{p.name}` | {p.kind} | `{p.default!r}`{unit} | {cell(p.range_text())} | '
                    f'{"no" if p.read_only else "yes"} | {cell(p.description)} |')
    return '\n'.join(rows)


# --------------------------------------------------------------------------- config/cglp.yaml

#: StageConfig effects: left to the preset in the generated YAML (shown commented out).
STAGE_EFFECTS = ('hardening', 'hardening_ref', 'mode_frequency', 'mode_damping',
                 'mode_mass_ratio', 'quantization', 'saturation', 'end_stop', 'delay',
                 'encoder_noise', 'encoder_noise_seed', 'substeps', 'integrator')

_YAML_HEAD = '''\
# cglp ROS 2 parameters: documented defaults of every node.
#
#   ros2 run cglp_ros controller --ros-args --params-file config/cglp.yaml
#   bringup --ros-args --params-file config/cglp.yaml -p controller:gamma:=0.2
#
# Keys are node names (controller, stage_sim, trajectory, recorder); "/**"
# applies to all of them.  A node's key here wins over a plain -p NAME:=VALUE,
# so on top of this file override with -p NODE:NAME:=VALUE.  Every value here
# is the built-in default, so the file documents; edit a copy.  Units are SI
# (m, s, V, Hz).  Doubles need a decimal point (ROS parameters are strictly
# typed).  "dynamic" parameters may be changed while running (ros2 param set);
# the others are read-only for the life of the node: restart it to change them.
# Generated by: python -m cglp_ros.params --yaml > config/cglp.yaml
'''


def _yaml_value(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        r = repr(v)
        return r if any(c in r for c in '.en') else r + '.0'
    if isinstance(v, str):
        return f'"{v}"'
    return str(v)


def _yaml_param(p: Param, commented: bool = False, value=None) -> list[str]:
    tags = ', '.join(x for x in (p.range_text(), p.unit, '' if p.read_only else 'dynamic') if x)
    v = p.default if value is None else value
    return [f'    # {p.description}' + (f' ({tags})' if tags else ''),
            f'    {"# " if commented else ""}{p.name}: {_yaml_value(v)}']


def yaml_text() -> str:
    """The text of ``config/cglp.yaml`` (every node's parameters with their documentation)."""
    common = {p.name for p in COMMON} | {'duration'}
    out = [_YAML_HEAD, '/**:', '  ros__parameters:']
    for p in COMMON:
        out += _yaml_param(p)
    # one run length for every node (stage and controller: the run ends after it;
    # trajectory: its length); in the node tables 0 means unlimited for the stage
    out += ['    # run length: the stage stops (lockstep) and the controller ends the run after '
            'round(duration fs) samples; the trajectory is this long (s; stage/controller: 0 = '
            'unlimited)', '    duration: 2.0']
    for name, table in (('controller', CONTROLLER), ('stage_sim', STAGE),
                        ('trajectory', TRAJECTORY)):
        out += ['', f'{name}:', '  ros__parameters:']
        first_effect = True
        for p in table:
            if p.name in common:
                continue
            if p.name in STAGE_EFFECTS:
                if first_effect:
                    out.append('    # --- effects: each defaults to the preset\'s value; '
                               'uncomment to override (values shown: spyder)')
                    first_effect = False
                out += _yaml_param(p, commented=True, value=preset_defaults('spyder')[p.name])
            else:
                out += _yaml_param(p)
    out += ['', 'recorder:', '  ros__parameters:',
            '    # output directory (absent or empty); "" = cglp_bag_<date> in the working '
            'directory', '    bag_path: ""',
            '    # storage plugin (mcap | sqlite3)', '    storage: "mcap"',
            '    # wall-time seconds per split; 0 = one split', '    split_seconds: 1.0',
            '    # bag timestamps: receive (receive time) | header (the sample time k/fs)',
            '    stamp_source: "receive"']
    return '\n'.join(out) + '\n'


if __name__ == '__main__':
    import sys
    if sys.argv[1:] == ['--yaml']:
        sys.stdout.write(yaml_text())
    elif sys.argv[1:] == ['--markdown']:
        for title, table in (('controller', CONTROLLER), ('stage_sim', STAGE),
                             ('trajectory', TRAJECTORY)):
            print(f'### {title}\n\n{markdown_table(table)}\n')
    else:
        print('usage: python -m cglp_ros.params --yaml | --markdown', file=sys.stderr)
        sys.exit(2)


# --------------------------------------------------------------------------- typed snapshots

_PY_TYPES = {'bool': bool, 'int': int, 'double': float, 'string': str,
             'string_array': tuple}
_SNAPSHOT_CLASSES: dict = {}


def snapshot_class(table, name: str):
    """The frozen dataclass with one typed field per parameter of ``table`` (cached).

    Nodes read ``self.p.sample_rate_hz`` instead of ``values['sample_rate_hz']``:
    a misspelt name fails at once, and a snapshot cannot be changed by accident
    (a parameter update builds a new one with :func:`snapshot`).
    """
    key = (name, tuple(p.name for p in table))
    cls = _SNAPSHOT_CLASSES.get(key)
    if cls is None:
        from dataclasses import asdict, make_dataclass
        fields = [(p.name, _PY_TYPES[p.kind]) for p in table]
        cls = make_dataclass(name, fields, frozen=True, slots=True,
                             namespace={'as_dict': lambda self: asdict(self),
                                        '__doc__': f'Frozen parameter values ({name}).'})
        _SNAPSHOT_CLASSES[key] = cls
    return cls


def snapshot(table, values: dict, name: str | None = None):
    """A frozen, typed snapshot of ``values`` (as :func:`declare_all` or
    :func:`check_update` return them) for the parameters of ``table``.

    Doubles given as integers become floats, string arrays tuples.

    Raises
    ------
    ParamError
        A parameter of ``table`` missing from ``values``.
    """
    if name is None:
        name = {id(CONTROLLER): 'ControllerParams', id(STAGE): 'StageParams',
                id(TRAJECTORY): 'TrajectoryParams'}.get(id(table), 'NodeParams')
    missing = [p.name for p in table if p.name not in values]
    if missing:
        raise ParamError(f'no value for parameter(s) {", ".join(missing)}')
    cls = snapshot_class(table, name)
    return cls(**{p.name: _PY_TYPES[p.kind](values[p.name]) for p in table})
