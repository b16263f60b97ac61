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
The one parameter schema of the cglp nodes: descriptor, default, range and validation.

One table per node (ros2_controllers / generate_parameter_library style):
:data:`CONTROLLER`, :data:`STAGE`, :data:`TRAJECTORY`, :data:`RECORDER` and
:data:`IDENTIFIER`.
Each :class:`Param` is declared once, with its type (from the default), range,
unit, when it may change and a description.  From it come

* the ROS ``ParameterDescriptor`` (type, description, ``FloatingPointRange``/
  ``IntegerRange``, ``read_only``, allowed choices in ``additional_constraints``)
  and the checks rclpy cannot express (choices, open bounds, cross-parameter
  rules): nodes call :func:`declare_all` once and :func:`check_update` from
  their ``add_on_set_parameters_callback``, so that a rejected set answers
  ``SetParametersResult(successful=False, reason=...)`` naming the parameter
  and its range, and changes nothing;
* ``config/cglp.yaml`` (:func:`yaml_text`) and the tables of ``doc/parameters.md``
  (:func:`markdown_table`): ``python -m cglp_ros.params --yaml | --markdown``;
  tests compare both files with the output;
* the command-line flags that mirror a parameter (:func:`add_flag`: the same
  type, range, choices and default; a test drives every such flag of ``cglp``
  against this schema).

The choice lists are the core's own constants (``ELEMENTS``, ``SCALE_RULES``,
``TESTS``, ``PRESETS``, ...), imported, never copied.

When a parameter may change (:attr:`Param.change`):

* ``running``: any time (``ros2 param set``), e.g. ``gamma``;
* ``configure``: the controller reads it in ``on_configure``; settable while
  the controller is unconfigured or inactive (cleanup or deactivate, set,
  configure), refused while active (:func:`check_update` with
  ``configurable=False``);
* ``restart``: ``read_only``; it truly needs a new node, and the descriptor
  says why.

Parameters with the same name in several nodes (e.g. ``sample_rate_hz``,
``mode``, ``duration``) mean the same thing everywhere, so one
``-p name:=value`` for a whole bringup process is consistent.

Units are SI (m, s, V, Hz) unless the name says otherwise.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import math
from typing import Any, Callable, Sequence

from cglp_core.design import GOALS, SCALE_RULES
from cglp_core.errors import ParameterError
from cglp_core.model.controllers import ELEMENTS
from cglp_core.model.frf_data import EXCITATIONS, MAX_AMPLITUDE_V, MAX_DURATION_S
from cglp_core.runtime.controller import ANTI_WINDUP, BACKENDS
from cglp_core.runtime.discretize import METHODS as DISCRETIZATIONS
from cglp_core.runtime.divergence import U_LIMIT_DEFAULT
from cglp_core.sim.experiment import TESTS
from cglp_ros.wire import topics as T
from stage_sim.physics import INTEGRATORS
from stage_sim.presets import PRESETS

__all__ = ['Param', 'RUNNING', 'CONFIGURE', 'RESTART', 'CONTROLLER', 'STAGE', 'TRAJECTORY',
           'RECORDER', 'IDENTIFIER', 'TABLES', 'MODES', 'STORAGES', 'STAMP_SOURCES',
           'ParamError',
           'declare_all', 'check_value', 'value_problem', 'check_update', 'cross_check',
           'command_limits', 'raised_limits', 'SAFETY_LIMITS', 'help_text', 'markdown_table',
           'yaml_text', 'values', 'by_name', 'parse_value', 'add_flag', 'given_flags']

#: How the stage advances (the ROS protocol's own choice, so it is declared here).
MODES = ('lockstep', 'realtime')
#: Recorder storage plugins (rosbags writers) and bag timestamp sources.  The schema is
#: the lowest layer that knows the recorder, so the recorder takes them from here.
STORAGES = ('mcap', 'sqlite3')
STAMP_SOURCES = ('receive', 'header')
INT_MAX = 2 ** 31 - 1

#: :attr:`Param.change`: when a parameter may change (module docstring).
RUNNING, CONFIGURE, RESTART = 'running', 'configure', 'restart'
_CHANGES = (RUNNING, CONFIGURE, RESTART)


class ParamError(ParameterError):
    """A ROS parameter value out of range; the message names it and the range."""


@dataclass(frozen=True)
class Param:
    """
    One ROS parameter.

    Attributes
    ----------
    name, default, description
        The type is that of ``default`` (:attr:`kind`).
    lo, hi : float, optional
        Inclusive bounds (rclpy's range semantics); ``lo_open`` excludes ``lo``
        (checked here, since ROS ranges are closed).
    choices : sequence of str, optional
        The allowed strings.
    change : {'running', 'configure', 'restart'}
        When the parameter may change (module docstring).
    why_fixed : str
        For ``restart``: why it needs a new node (shown in the descriptor).
    unit : str
        SI unit, shown after values and ranges.
    unset : optional
        The value that stands for "no value" (not set, use the rule in the
        description, e.g. ``pm_deg = 0``; no limit, e.g. ``saturation = 0``).  A
        command-line flag whose default is None leaves it out of its range:
        there, leaving the flag out is how one says "no value".
    int_ok : bool
        A double that also takes an integer (``dynamic_typing``), for values a
        user writes by hand, e.g. ``max_bag_duration:=2``.
    check : callable, optional
        ``check(value) -> problem or None`` for rules a range cannot express.

    """

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: Sequence[str] | None = None
    change: str = RESTART
    why_fixed: str = ''
    unit: str = ''
    unset: Any = None
    int_ok: bool = False
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)

    def __post_init__(self):
        if self.change not in _CHANGES:
            raise ValueError(f'{self.name}: change must be one of {_CHANGES}')
        if self.change == RESTART and not self.why_fixed:
            raise ValueError(f'{self.name}: a read-only parameter must say why (why_fixed)')
        if self.choices is not None:
            object.__setattr__(self, 'choices', tuple(self.choices))

    @property
    def kind(self) -> str:
        """Return the ROS type: ``bool``, ``int``, ``double``, ``string`` or ``string_array``."""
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

    @property
    def read_only(self) -> bool:
        """Tell if fixed for the life of the node (rclpy refuses to set it in every state)."""
        return self.change == RESTART

    @property
    def dynamic(self) -> bool:
        """May change while the node runs."""
        return self.change == RUNNING

    def range_text(self, exclude_unset: bool = False) -> str:
        """
        ``'(0, 5000]'``, ``'a | b'`` or ``''``.

        ``exclude_unset`` opens the bound that equals :attr:`unset` (a flag's view).
        """
        if self.choices:
            return ' | '.join(self.choices)
        if self.lo is None and self.hi is None:
            return ''
        lo = '-inf' if self.lo is None else f'{self.lo:g}'
        hi = 'inf' if self.hi is None else f'{self.hi:g}'
        lo_open = self.lo_open or (exclude_unset and self.unset is not None
                                   and self.unset == self.lo)
        hi_open = exclude_unset and self.unset is not None and self.unset == self.hi
        return f'{"(" if lo_open else "["}{lo}, {hi}{")" if hi_open else "]"}'

    def change_text(self) -> str:
        """When it may change, in words (descriptor, YAML, tables)."""
        if self.change == RUNNING:
            return 'may change while running'
        if self.change == CONFIGURE:
            return 'set while unconfigured or inactive; takes effect at the next configure'
        return f'read-only: {self.why_fixed}'

    def descriptor(self):
        """Build the rclpy ``ParameterDescriptor``."""
        from rcl_interfaces.msg import (
            FloatingPointRange,
            IntegerRange,
            ParameterDescriptor,
            ParameterType,
        )
        types = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
                 'double': ParameterType.PARAMETER_DOUBLE,
                 'string': ParameterType.PARAMETER_STRING,
                 'string_array': ParameterType.PARAMETER_STRING_ARRAY}
        unit = f' [{self.unit}]' if self.unit else ''
        d = ParameterDescriptor(name=self.name, type=types[self.kind],
                                description=f'{self.description}{unit} ({self.change_text()})',
                                read_only=self.read_only, dynamic_typing=self.int_ok)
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


def value_problem(p: Param, value, exclude_unset: bool = False) -> str | None:
    """
    Say what is wrong with ``value`` for ``p`` (``'6000 is out of range (0, 5000] Hz'``), or None.

    ``exclude_unset``: the range is shown as a flag sees it (:meth:`Param.range_text`).
    """
    kind = p.kind
    rng = p.range_text(exclude_unset)
    unit = f' {p.unit}' if p.unit else ''
    if kind in ('double', 'int'):
        integer = kind == 'int'
        if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
            return f'{value!r} is not {"an integer" if integer else "a number"} in {rng}'
        if not integer and math.isnan(value):
            return f'NaN is not a number in {rng}'
        lo = -math.inf if p.lo is None else p.lo
        hi = math.inf if p.hi is None else p.hi
        if value < lo or value > hi or (p.lo_open and value <= lo):
            return f'{value if integer else format(value, "g")} is out of range {rng}{unit}'
    elif kind == 'bool':
        if not isinstance(value, bool):
            return f'{value!r} is not true or false'
    elif kind == 'string':
        if not isinstance(value, str):
            return f'{value!r} is not a string'
        if p.choices and value not in p.choices:
            return f'{value!r} is not one of {", ".join(p.choices)}'
    elif kind == 'string_array':
        if isinstance(value, str) or not all(isinstance(v, str) for v in value):
            return f'{value!r} is not a list of strings'
    if p.check is not None:
        return p.check(value)
    return None


def check_value(p: Param, value) -> str | None:
    """Why ``value`` is not allowed for ``p``, naming it (None when it is)."""
    problem = value_problem(p, value)
    return None if problem is None else f'{p.name}: {problem}'


# --------------------------------------------------------------------------- tables

def _p(*args, **kwargs) -> Param:
    return Param(*args, **kwargs)


#: The plain nodes' settle time after their subscribers matched.  A writer that sees a
#: reader matched does not mean the reader has matched the writer yet (discovery is
#: one-sided for a while), and what is sent meanwhile is lost: a lost first lockstep
#: message (y_0, the first reference preview) stalls the loop for good.  0.2 s was not
#: enough for separate processes on a loaded 2-core machine.
START_SETTLE_S = 1.0


def _common(change: str, why_fixed: str = '') -> tuple[Param, ...]:
    """Return the parameters every node has; how they may change depends on the node."""
    kw = {'change': change, 'why_fixed': why_fixed}
    return (
        _p('sample_rate_hz', 10000.0, 'sample (control) rate fs; stamps are k/fs', 1.0, 1e6,
           unit='Hz', **kw),
        _p('mode', MODES[0], 'lockstep: the stage advances when u_k arrives (deterministic); '
           'realtime: the stage steps on a wall-clock timer holding the last command',
           choices=MODES, **kw),
        _p('diagnostics_period_s', 1.0, 'wall-clock period of /diagnostics (faults are also '
           "reported when they happen; diagnostic_updater's diagnostic_updater.period)", 0.01,
           3600.0, unit='s', **kw),
        _p('hardware_id', '', 'hardware_id of the /diagnostics statuses; "" = the namespace '
           '(axis1 for /axis1), or the node name in the root namespace', **kw),
        _use_fqn_param(kw),
    )


def _use_fqn_param(kw) -> Param:
    return _p('diagnostic_use_fqn', True, 'status names "<fully qualified node name>: <task>" '
              "(/axis1/controller: control loop); false = diagnostic_updater's default, the "
              'plain node name (controller: control loop)', **kw)


#: Why the plain (non-lifecycle) nodes need a restart: they have no configure transition.
_STAGE_FIXED = ('stage_sim builds its model, topics and timers at start-up and has no '
                'configure transition; restart it')
_TRAJECTORY_FIXED = ('trajectory sets up its reference at start-up and has no '
                     'configure transition; restart it')
_IDENTIFIER_FIXED = ('identifier plans and checks the whole excitation at start-up and has no '
                     'configure transition; restart it')
_RECORDER_FIXED = 'the recorder opens its bag and subscriptions at start-up; restart it'

_CFG = {'change': CONFIGURE}
_RUN = {'change': RUNNING}

CONTROLLER = _common(CONFIGURE) + (
    _p('autostart', True, 'configure and activate at start-up (so a plain ros2 run closes '
       'the loop); false: wait for lifecycle transitions',
       why_fixed='it acts once, when the node starts'),
    _p('element', 'cglp-gfore', 'controller family (reset element of the PID)',
       choices=ELEMENTS, **_CFG),
    # -1 is out for every element: the describing function needs I + A_rho e^(A pi/w)
    # invertible, which fails for an integrator (ri) and makes alpha unbounded for CgLp
    _p('gamma', 0.5, 'reset value of the reset element; may change while running (redesign, '
       'bumpless switch at the next sample)', -1.0, 1.0, lo_open=True, **_RUN),
    # The lower bounds of beta and the ratios keep the element's corners representable:
    # a corner 1e-209 times wc underflows and divides by zero in the DF.
    _p('beta', 1.0, 'damping of the second-order CgLp (GSORE)', 1e-3, 10.0, **_CFG),
    _p('wc_hz', 100.0, 'reference-design crossover frequency', 0.0, 5000.0, lo_open=True,
       unit='Hz', **_CFG),
    _p('pm_deg', 0.0, 'reference-design phase margin; 0 = use ref_scale instead', 0.0, 89.0,
       unit='deg', unset=0.0, **_CFG),
    _p('ref_scale', 2.9, 'lead-lag scale a of the reference linear PID (wd = wc/a, '
       'wt = a wc), used when pm_deg = 0', 1.0, 100.0, lo_open=True, **_CFG),
    _p('wr_ratio', 1.0, 'CgLp corner wr / wc', 1e-3, 100.0, **_CFG),
    _p('wf_ratio', 10.0, 'CgLp lead pole wf / wc (must exceed wr_ratio)', 1e-3, 1000.0,
       **_CFG),
    _p('goal', GOALS[0], 'design procedure: tracking = same bandwidth and phase margin as '
       'the reference; bandwidth = more bandwidth at the same precision', choices=GOALS,
       **_CFG),
    _p('discretization', DISCRETIZATIONS[0], 'discretization of the linear dynamics',
       choices=DISCRETIZATIONS, **_CFG),
    _p('prewarp', False, 'prewarp the Tustin discretization at wc', **_CFG),
    _p('backend', BACKENDS[0], 'step kernel: auto (numba when available), numba or python',
       choices=BACKENDS, **_CFG),
    _p('scale_rule', SCALE_RULES[0], 'lead-lag scale rule: paper = SPEC step 5 as the seed '
       'paper (gamma = 1 gives the reference scale for every element); margin = meet the '
       'reference phase margin exactly', choices=SCALE_RULES, **_CFG),
    _p('amplifier_limit', 0.0, "the stage amplifier's limit, the default of u_min/u_max; "
       'bringup and the launch file set it from the stage (stage_sim saturation); 0 = none',
       0.0, 1e6, unit='V', unset=0.0, **_CFG),
    _p('u_min', 0.0, 'lower command limit (output saturation); 0 = -amplifier_limit',
       -1e6, 0.0, unit='V', unset=0.0, **_CFG),
    _p('u_max', 0.0, 'upper command limit (output saturation); 0 = +amplifier_limit',
       0.0, 1e6, unit='V', unset=0.0, **_CFG),
    _p('anti_windup', ANTI_WINDUP[0], 'integrator anti-windup at saturation',
       choices=ANTI_WINDUP, **_CFG),
    _p('aw_gain', 0.0, 'back-calculation gain; 0 = the runtime default', 0.0, 1e9,
       unit='1/s', unset=0.0, **_CFG),
    # Reset variants (SPEC section 6, cglp_core.runtime.controller "Reset variants").
    _p('reset_band', 0.0, 'reset band delta: reset when e crosses -delta going up or +delta '
       'going down; 0 = zero crossings; whole encoder counts (100 nm on spyder) keep the edge '
       'exact', 0.0, 1e-3, unit='m', **_CFG),
    _p('reset_min_interval', 0.0, 'time regularisation: a crossing within this time of the '
       'previous reset does not reset; 0 = off', 0.0, 1.0, unit='s', **_CFG),
    _p('reset_filter_hz', 0.0, 'corner of a first-order low-pass on the reset trigger (the '
       'reset decision uses the filtered e); 0 = off; below sample_rate_hz/2', 0.0, 1e6,
       unit='Hz', **_CFG),
    _p('e_limit', 1e-3, 'divergence: |e| beyond this for divergence_hold_samples samples '
       'stops the loop (0 V, lifecycle inactive)', 0.0, 1.0, lo_open=True, unit='m', **_RUN),
    _p('u_limit', U_LIMIT_DEFAULT, 'divergence: |u| (before saturation) beyond this for '
       'divergence_hold_samples samples stops the loop', 0.0, 1e6, lo_open=True, unit='V',
       **_RUN),
    _p('divergence_hold_samples', 100, 'consecutive samples beyond a limit that count as '
       'divergence', 1, INT_MAX, **_RUN),
    _p('noise_amplitude', 0.0, 'precision test: uniform noise in [-a, a] added to the '
       'measured position fed back (cglp_core.sim.simulate.measurement_noise, indexed by the '
       'sample k); 0 = none', 0.0, 1e-3, unit='m', **_CFG),
    _p('noise_seed', 0, 'seed of the injected measurement noise', 0, INT_MAX, **_CFG),
    _p('duration', 0.0, 'lockstep: the run ends after round(duration fs) samples (no stall is '
       'reported after the last one); 0 = unlimited', 0.0, 1e6, unit='s', unset=0.0, **_CFG),
    _p('stall_timeout_factor', 10.0, 'realtime: no encoder sample or reference for this many '
       'sample periods = stalled input: hold 0 V and report', 1.0, 1e6, **_RUN),
    _p('lockstep_stall_timeout_s', 1.0, 'lockstep: wall time without the input the loop waits '
       'for before it is a stall (sample time does not advance while waiting, so a wall-clock '
       'limit of a few sample periods would fire on scheduling jitter)', 0.001, 3600.0,
       unit='s', **_RUN),
    _p('design_file', '', 'design file (cglp tune --out DIR/best_design.json): the controller '
       'takes its design numbers instead of designing from gamma, beta, wc_hz, ...; its '
       "element must be this node's element; '' = design from the parameters",
       change=CONFIGURE),
    _p('exit_when_finished', False, 'end the process once the run is finished (duration > 0; '
       'the launch file sets it, so the launch ends with the run)', **_RUN),
    _p('stop_on_recording_failure', False, 'stop the loop at 0 V (deactivate) when the '
       'recorder reports on cglp/recording that recording failed (disk full, ...); the loop '
       'is then not run unrecorded. Off: the failure is an ERROR status and the loop goes '
       'on. cglp experiment sets it', **_RUN),
)

_SF = {'why_fixed': _STAGE_FIXED}

STAGE = _common(RESTART, _STAGE_FIXED) + (
    _p('preset', 'spyder', 'stage_sim preset: nominal = the identified linear model only; '
       'spyder = with the documented real effects. Each effect parameter below defaults to '
       "the preset's value", choices=tuple(PRESETS), **_SF),
    _p('initial_position', -0.5e-3, 'start at rest here (the tracking trajectory starts at '
       '-amplitude)', -0.1, 0.1, unit='m', **_SF),
    _p('duration', 0.0, 'lockstep: stop after round(duration fs) samples (0 = run until '
       'stopped)', 0.0, 1e6, unit='s', unset=0.0, **_SF),
    _p('wait_for_subscribers', 1, 'start once the encoder has this many matched subscribers '
       '(controller, recorder, ...), the command a publisher and cglp/clock a subscriber (the '
       'trajectory); 0 = start at once', 0, 1000, **_SF),
    _p('start_settle_s', START_SETTLE_S, 'extra wait after the subscribers matched (discovery '
       'of the other endpoints)', 0.0, 60.0, unit='s', **_SF),
    _p('autostart', True, 'start by itself once the subscribers matched; false: an in-process '
       'owner calls start()', **_SF),
    _p('publish_clock', True, 'publish cglp/clock (rosgraph_msgs/Clock, relative: one per '
       'axis) with the sample time; the trajectory paces its preview on it', **_SF),
    _p('publish_sim_clock', False, 'lockstep only: also publish the absolute /clock that '
       'use_sim_time nodes follow (one stage per ROS graph; realtime runs on wall time)',
       **_SF),
    _p('clock_every', 1, 'cglp/clock once every this many samples (1 = every sample; the '
       'trajectory paces its preview on it, so keep it below preview_samples/2)', 1, 100000,
       unit='samples', **_SF),
    _p('recorder_window', 0, 'lockstep: the recorder paces the loop; y_k waits while k is more '
       "than this many samples ahead of the recorder's progress (cglp/recorder/progress), "
       'so a slow or paused recorder slows or holds the loop instead of losing samples; 0 = '
       "no pacing. Below the publishers' history (what a paused recorder has not "
       'acknowledged waits there); the launch file sets 500 in lockstep', 0, T.QOS_DEPTH - 1,
       unit='samples', **_SF),
    _p('stall_timeout_factor', 10.0, 'realtime: no command for this many sample periods = '
       'stalled controller: hold 0 V and report', 1.0, 1e6, **_RUN),
    _p('resend_period_s', 0.1, 'lockstep: send y_k and cglp/clock k again after this long '
       'without u_k (a restarted or paused peer, a lost message: the loop resynchronises on '
       'it)', 0.001, 60.0, unit='s', **_RUN),
    _p('lockstep_stall_timeout_s', 1.0, 'lockstep: wall time without u_k before the stage '
       'reports the controller stalled (an ERROR naming it)', 0.001, 3600.0, unit='s',
       **_RUN),
    # physical effects (StageConfig); defaults replaced by the preset's values
    _p('hardening', 0.0, 'flexure hardening c in k x (1 + c (x/hardening_ref)^2)', 0.0, 1.0,
       **_SF),
    _p('hardening_ref', 0.5e-3, 'deflection at which the secant stiffness is (1 + c) k',
       0.0, 0.1, lo_open=True, unit='m', **_SF),
    _p('mode_frequency', 0.0, 'collocated second mode resonance; 0 = none, else [100, fs/2]',
       0.0, 5e5, unit='Hz', unset=0.0, **_SF),
    _p('mode_damping', 0.02, 'damping ratio of the second mode', 0.0, 1.0, lo_open=True,
       **_SF),
    _p('mode_mass_ratio', 0.2, 'second-mode mass over the total mass', 0.0, 0.9,
       lo_open=True, **_SF),
    _p('quantization', 0.0, 'encoder resolution; 0 = none', 0.0, 1e-3, unit='m', **_SF),
    _p('saturation', 0.0, 'amplifier limit; 0 = none', 0.0, 1e6, unit='V', unset=0.0, **_SF),
    _p('end_stop', 0.0, 'end stops at +/-end_stop; 0 = none', 0.0, 1.0, unit='m', unset=0.0,
       **_SF),
    _p('delay', 0, 'measurement transport delay', 0, 10000, unit='samples', **_SF),
    _p('encoder_noise', 0.0, 'uniform encoder noise half-width (in the stage, unlike the '
       "controller's injected noise_amplitude)", 0.0, 1e-3, unit='m', **_SF),
    _p('encoder_noise_seed', 0, 'seed of the encoder noise', 0, INT_MAX, **_SF),
    _p('substeps', 10, 'RK4 substeps per sample (non-linear dynamics)', 10, 1000, **_SF),
    _p('integrator', INTEGRATORS[0], 'auto: exact ZOH when linear, else RK4',
       choices=INTEGRATORS, **_SF),
)

_TF = {'why_fixed': _TRAJECTORY_FIXED}

TRAJECTORY = _common(RESTART, _TRAJECTORY_FIXED) + (
    _p('test', TESTS[0], 'tracking = fourth-order triangle reference with model '
       'feedforward; precision = zero reference', choices=TESTS, **_TF),
    _p('duration', 2.0, 'length of the trajectory; afterwards the last value is held',
       0.0, 1e6, lo_open=True, unit='s', **_TF),
    _p('amplitude', 0.5e-3, 'triangle amplitude (peak-to-peak = 2 amplitude)', 0.0, 0.1,
       lo_open=True, unit='m', **_TF),
    _p('period', 0.0, 'triangle period; 0 = the experiment default', 0.0, 1e4, unit='s',
       unset=0.0, **_TF),
    _p('preview_samples', 200, 'publish up to this many samples ahead of the stage cglp/clock '
       '(well below the QoS depth 1000)', 1, 800, unit='samples', **_TF),
    _p('wait_for_subscribers', 1, 'start once the reference has this many matched '
       'subscribers', 0, 1000, **_TF),
    _p('start_settle_s', START_SETTLE_S, 'extra wait after the subscribers matched', 0.0,
       60.0, unit='s', **_TF),
)

_IF = {'why_fixed': _IDENTIFIER_FIXED}

IDENTIFIER = _common(RESTART, _IDENTIFIER_FIXED) + (
    _p('excitation', EXCITATIONS[0], 'multisine (periodic, low crest factor) | chirp '
       '(periodic log sweep) | noise (uniform white)', choices=EXCITATIONS, **_IF),
    _p('amplitude', 0.0, 'peak excitation; 0 = automatic (5 V lowered as far as the limits '
       'require)', 0.0, MAX_AMPLITUDE_V, unit='V', unset=0.0, **_IF),
    _p('f_min_hz', 1.0, 'lowest frequency and frequency resolution (one period = 1/f_min)',
       0.0, 5e5, lo_open=True, unit='Hz', **_IF),
    _p('f_max_hz', 4000.0, 'highest frequency, below sample_rate_hz/2', 0.0, 5e5,
       lo_open=True, unit='Hz', **_IF),
    _p('duration', 10.0, 'record length (whole periods; the first ones settle); the '
       'stage is then commanded 0 V (open loop) or regulated without excitation', 0.0,
       MAX_DURATION_S, lo_open=True, unit='s', **_IF),
    _p('points', 200, 'log-spaced frequencies requested', 2, 10000, **_IF),
    _p('seed', 0, 'noise excitation seed', 0, INT_MAX, **_IF),
    _p('closed_loop', False, 'false: publish the excitation as the command (open-loop stable '
       'stage, no controller); true: publish it as the feedforward u_ff of a zero-motion '
       'reference, so the controller (the reference linear PID: element linear) adds it at '
       'the plant input', **_IF),
    _p('stage_preset', 'spyder', 'stage_sim preset whose amplifier limit and end stops apply '
       'when amplifier_limit / end_stop are 0', choices=tuple(PRESETS), **_IF),
    _p('amplifier_limit', 0.0, "the stage amplifier's limit the excitation must respect; 0 "
       "= the stage_preset's (none for nominal)", 0.0, 1e6, unit='V', unset=0.0, **_IF),
    _p('end_stop', 0.0, "the stage's end stops at +/-end_stop; 0 = the stage_preset's (none "
       'for nominal)', 0.0, 1.0, unit='m', unset=0.0, **_IF),
    _p('initial_position', 0.0, 'where the stage rests at the start (the end-stop check uses '
       'the distance from here; the first encoder reading is checked again)', -0.1, 0.1,
       unit='m', **_IF),
    _p('preview_samples', 200, 'closed loop: publish up to this many samples ahead of the '
       'stage cglp/clock (well below the QoS depth 1000)', 1, 800, unit='samples', **_IF),
    _p('wait_for_subscribers', 1, 'closed loop: start once the reference has this many '
       'matched subscribers (open loop answers every encoder sample from the first)', 0, 1000,
       **_IF),
    _p('start_settle_s', START_SETTLE_S, 'extra wait after the subscribers matched', 0.0,
       60.0, unit='s', **_IF),
    _p('exit_when_finished', False, 'end the process once the record is finished (the launch '
       'file sets it with identify:=true, so the launch ends with the identification)', **_IF),
)

#: The longest storage file the recorder accepts (one day of wall time).
MAX_BAG_DURATION = 24 * 3600.0
#: The shortest non-zero file duration: a timer much faster would spend the recorder on splitting.
MIN_BAG_DURATION = 0.01
#: The smallest non-zero size limit: one mcap chunk is up to 1 MiB, sqlite3 pages 4 KiB.
MIN_BAG_SIZE = 4096
#: The largest size limit (1 TB).
MAX_BAG_SIZE = 10 ** 12


def _max_bag_duration_problem(value) -> str | None:
    # 0 switches duration splitting off; in between 0 and the minimum there is nothing sensible.
    if isinstance(value, (int, float)) and not isinstance(value, bool) \
            and 0.0 < value < MIN_BAG_DURATION:
        return (f'{value:g} is out of range: 0 (no splitting by duration) or '
                f'{MIN_BAG_DURATION:g}..{MAX_BAG_DURATION:g} s')
    return None


def _max_bag_size_problem(value) -> str | None:
    if isinstance(value, int) and not isinstance(value, bool) and 0 < value < MIN_BAG_SIZE:
        return (f'{value} is out of range: 0 (no splitting by size) or '
                f'{MIN_BAG_SIZE}..{MAX_BAG_SIZE} bytes')
    return None


_RF = {'why_fixed': _RECORDER_FIXED}

RECORDER = (
    _p('bag_path', '', 'output directory (must be absent or empty); "" = '
       'cglp_bag_<date> in the working directory', **_RF),
    _p('storage', STORAGES[0], 'rosbag2 storage plugin', choices=STORAGES, **_RF),
    _p('max_bag_duration', 1.0, 'close the open storage file of the bag and start the next '
       'one every this many seconds of wall time (bounds what a SIGKILL can lose); '
       '0 = no splitting by duration', 0.0, MAX_BAG_DURATION, unit='s', int_ok=True,
       check=_max_bag_duration_problem, **_RF),
    _p('max_bag_size', 0, 'also close the open storage file once it holds this many bytes '
       '(as ros2 bag record --max-bag-size); 0 = no splitting by size', 0, MAX_BAG_SIZE,
       unit='B', check=_max_bag_size_problem, **_RF),
    _p('topics', list(T.RECORDED), 'topics to record: TOPIC (a cglp topic) or '
       'TOPIC=pkg/msg/Type', **_RF),
    _p('stamp_source', STAMP_SOURCES[0], 'bag timestamps: receive = the receive time (as '
       'ros2 bag record); header = the header stamp (the sample time k/fs)',
       choices=STAMP_SOURCES, **_RF),
    _p('record_all_diagnostics', False, '/diagnostics is one topic for every axis: false = '
       'record the statuses of this namespace only (a status name in it, or its hardware_id); '
       'true = every status (always so in the root namespace)', **_RF),
    _p('hardware_id', '', "hardware_id of the recorder's status and of the statuses it keeps; "
       '"" = the namespace (axis1 for /axis1), or the node name in the root namespace', **_RF),
    _use_fqn_param(_RF),
)

#: Every node's table, by node name.
TABLES = {'controller': CONTROLLER, 'stage_sim': STAGE, 'trajectory': TRAJECTORY,
          'recorder': RECORDER, 'identifier': IDENTIFIER}


def by_name(table) -> dict[str, Param]:
    """``{name: Param}`` of a table."""
    return {p.name: p for p in table}


# --------------------------------------------------------------------------- cross checks

def cross_check(table, values: dict) -> str | None:
    """Rules between parameters of one node (None when consistent)."""
    names = by_name(table)
    if 'u_min' in names:
        u_min, u_max = command_limits(values)
        amp = values['amplifier_limit']
        if amp and (u_max > amp or u_min < -amp):
            return (f'u_min/u_max ({u_min:g}/{u_max:g} V) must lie within the stage amplifier '
                    f'limit +/-amplifier_limit = +/-{amp:g} V')
        if not u_min < u_max:
            return (f'u_min ({u_min:g} V) must be below u_max ({u_max:g} V) (0 means '
                    f'-/+amplifier_limit, {values["amplifier_limit"]:g} V; 0 = none)')
        if values['wf_ratio'] <= values['wr_ratio']:
            return (f'wf_ratio ({values["wf_ratio"]:g}) must exceed wr_ratio '
                    f'({values["wr_ratio"]:g})')
        if values['wc_hz'] >= values['sample_rate_hz'] / 2:
            return (f'wc_hz ({values["wc_hz"]:g} Hz) must be below the Nyquist frequency '
                    f'sample_rate_hz/2 = {values["sample_rate_hz"] / 2:g} Hz')
        if 'reset_filter_hz' in names and \
                values['reset_filter_hz'] >= values['sample_rate_hz'] / 2:
            return (f'reset_filter_hz ({values["reset_filter_hz"]:g} Hz) must be 0 (off) or '
                    f'below sample_rate_hz/2 = {values["sample_rate_hz"] / 2:g} Hz')
    if 'mode_frequency' in names:
        f = values['mode_frequency']
        nyq = values['sample_rate_hz'] / 2
        if f != 0.0 and not 100.0 <= f <= nyq:
            return (f'mode_frequency = {f:g} Hz must be 0 (none) or in [100, fs/2 = {nyq:g}] Hz')
        if values.get('publish_sim_clock') and values['mode'] != 'lockstep':
            return ('publish_sim_clock: true needs mode lockstep (realtime mode runs on wall '
                    'time and publishes no /clock)')
        lim = values['end_stop']
        if lim > 0 and abs(values['initial_position']) > lim:
            return (f'initial_position = {values["initial_position"]:g} m lies beyond the end '
                    f'stops +/-{lim:g} m')
    return None


#: The parameters that bound what the loop may do to the stage.  Raising one (a wider
#: command range, a looser divergence limit) is allowed only while the node is
#: unconfigured; lowering one is allowed whenever the parameter itself may change.
SAFETY_LIMITS = ('u_min', 'u_max', 'e_limit', 'amplifier_limit')


def raised_limits(current: dict, new: dict) -> list[str]:
    """
    Name the safety limits that ``new`` loosens against ``current`` (``'u_max 5 -> 10 V'``).

    The command limits are compared as they act (:func:`command_limits`: 0
    means the amplifier's limit, or none), so ``u_max: 0`` on a stage without
    amplifier limit is a raise to infinity.
    """
    out = []
    if 'u_min' in current:
        (cu_min, cu_max), (nu_min, nu_max) = command_limits(current), command_limits(new)
        if nu_max > cu_max:
            out.append(f'u_max {cu_max:g} -> {nu_max:g} V')
        if nu_min < cu_min:
            out.append(f'u_min {cu_min:g} -> {nu_min:g} V')
        ca, na = current['amplifier_limit'] or math.inf, new['amplifier_limit'] or math.inf
        if na > ca:
            out.append(f'amplifier_limit {ca:g} -> {na:g} V')
    if 'e_limit' in current and new['e_limit'] > current['e_limit']:
        out.append(f'e_limit {current["e_limit"]:g} -> {new["e_limit"]:g} m')
    return out


def command_limits(values: dict) -> tuple[float, float]:
    """
    Return the controller's ``(u_min, u_max)`` in V: as set, else from ``amplifier_limit``.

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
#: The StageConfig effects: they default to the preset's values (the generated YAML shows
#: them commented out).
STAGE_EFFECTS = tuple(_FIELDS)
_ZERO_IS_INF = ('saturation', 'end_stop')


def preset_defaults(preset: str) -> dict:
    """ROS parameter values equal to ``preset`` (StageConfig defaults + the preset)."""
    from stage_sim.physics import StageConfig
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
    """
    Declare every parameter of ``table`` on ``node``; return the values.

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
    """Read the node's current values of the parameters of ``table``."""
    return {p.name: node.get_parameter(p.name).value for p in table}


def check_update(table, current: dict, parameters, configurable: bool = False,
                 unconfigured: bool | None = None) -> tuple[dict, str | None]:
    """
    Validate a set request against ``table``: ``(new values, reason or None)``.

    Only parameters of ``table`` are checked (others, e.g. ``use_sim_time``,
    pass).  Read-only parameters are refused by rclpy before this runs.

    Parameters
    ----------
    table : tuple of Param
        The node's parameters.
    current : dict
        The node's values now.
    parameters : iterable of rclpy ``Parameter``
        The request.
    configurable : bool
        The lifecycle node is unconfigured or inactive, so the ``configure``
        parameters may change (they take effect at the next configure).  False
        (active, or a caller that does not say): a change to one is refused.
    unconfigured : bool, optional
        The lifecycle node is unconfigured: only then may a safety limit
        (:data:`SAFETY_LIMITS`) be raised (:func:`raised_limits`).  None: the
        table's node has no such rule.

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
        if p.change == CONFIGURE and not configurable and param.value != current.get(p.name):
            return current, (f'{p.name} is read-only while the node is active: it takes '
                             'effect at configure; deactivate and cleanup first, set it, then '
                             'configure and activate')
        new[param.name] = param.value
    reason = cross_check(table, new)
    if reason:
        return current, reason
    if unconfigured is False:
        raised = raised_limits(current, new)
        if raised:
            return current, (f'{", ".join(raised)}: a safety limit may be raised only while '
                             'the node is unconfigured (deactivate, cleanup, set it, configure, '
                             'activate); lowering it is allowed')
    return new, None


# --------------------------------------------------------------------------- command lines

def parse_value(p: Param, text: str, exclude_unset: bool = False):
    """
    Parse a command-line word as a value of ``p``.

    Parameters
    ----------
    p : Param
        The parameter the flag mirrors.
    text : str
        The word from the command line.
    exclude_unset : bool
        Refuse :attr:`Param.unset` (a flag left out already means "not set").

    Raises
    ------
    ParamError
        Not a value of ``p``; the message says why and gives the range.

    """
    kind = p.kind
    value: Any = text
    if kind in ('double', 'int'):
        try:
            value = int(text) if kind == 'int' else float(text)
        except ValueError:
            what = 'an integer' if kind == 'int' else 'a number'
            raise ParamError(f'{text!r} is not {what} in {p.range_text(exclude_unset)}') \
                from None
    problem = value_problem(p, value, exclude_unset)
    if problem is None and exclude_unset and p.unset is not None and value == p.unset:
        problem = (f'{text} means "not set" ({p.description}); leave the flag out instead; '
                   f'range {p.range_text(exclude_unset=True)}')
    if problem is not None:
        raise ParamError(problem)
    return value


class _FlagType:
    """argparse ``type=`` that parses and checks a word as a value of one :class:`Param`."""

    def __init__(self, param: Param, exclude_unset: bool):
        self.param = param
        self.exclude_unset = exclude_unset
        self.__name__ = param.kind        # argparse names the type in some messages

    def __call__(self, text: str):
        try:
            return parse_value(self.param, text, self.exclude_unset)
        except ParamError as exc:
            # argparse prints "PROG: error: argument --flag: <this>" and exits 2
            raise argparse.ArgumentTypeError(str(exc)) from None


class _StoreGiven(argparse.Action):
    """
    argparse's store, and the flag noted in ``namespace.given_flags``.

    A default cannot tell "left out" from "given the default value"; commands
    that refuse flags which do not apply need to know what the user wrote.
    """

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        given = set(getattr(namespace, 'given_flags', ()))
        given.add(option_string)
        namespace.given_flags = given


def given_flags(args) -> set[str]:
    """
    Return the flags made by :func:`add_flag` that the command line gave.

    E.g. ``{'--beta'}``.
    """
    return set(getattr(args, 'given_flags', ()))


_SAME = object()


def add_flag(parser, p: Param, flag: str | None = None, *, default=_SAME,
             help: str | None = None,  # noqa: A002 - argparse's keyword
             **kwargs):
    """
    Add a command-line flag that mirrors parameter ``p``; return the argparse action.

    The flag (default ``--`` + the name with dashes) takes the parameter's
    type, range and choices, checked while parsing; its default is the
    parameter's unless ``default`` is given.  A ``default`` of None means
    "not given" and leaves :attr:`Param.unset` out of the range.  ``help``
    replaces the description; range, unit and default are appended.
    Other keyword arguments go to ``add_argument`` (e.g. ``nargs``,
    ``required``, ``metavar``).
    """
    flag = flag or '--' + p.name.replace('_', '-')
    default = p.default if default is _SAME else default
    exclude_unset = default is None
    rng = p.range_text(exclude_unset)
    unit = f' {p.unit}' if p.unit else ''
    shown = [] if not rng or p.choices else [rng + unit]
    if default is not None and not kwargs.get('required'):
        shown.append(f'default {default:g}' if isinstance(default, float) else
                     f'default {default}')
    text = (help or p.description) + (f' ({"; ".join(shown)})' if shown else '')
    if p.choices:
        kwargs.setdefault('choices', p.choices)
    elif p.kind in ('double', 'int'):
        kwargs.setdefault('type', _FlagType(p, exclude_unset))
    kwargs.setdefault('action', _StoreGiven)
    return parser.add_argument(flag, default=default, help=text.replace('%', '%%'), **kwargs)


def help_text(table, title: str) -> str:
    """Parameter table for ``--help`` epilogs."""
    lines = [f'{title} (--ros-args -p NAME:=VALUE or --params-file FILE):']
    for p in table:
        rng = p.range_text()
        unit = f' {p.unit}' if p.unit else ''
        when = {RUNNING: ', dynamic', CONFIGURE: ', set before configure',
                RESTART: ', read-only'}[p.change]
        lines.append(f'  {p.name} ({p.kind}, default {p.default!r}{unit}'
                     f'{", " + rng if rng else ""}{when})')
        lines.append(f'      {p.description}')
    return '\n'.join(lines)


_CHANGE_CELL = {RUNNING: 'any time', CONFIGURE: 'unconfigured or inactive',
                RESTART: 'restart'}


def markdown_table(table) -> str:
    """Format the same parameter table as Markdown (doc/parameters.md)."""
    rows = ['| parameter | type | default | range | may change | meaning |',
            '|---|---|---|---|---|---|']

    def cell(text: str) -> str:
        # Choice lists are written "a | b"; a bare pipe would split the table cell.
        return text.replace('|', '\\|')

    for p in table:
        unit = f' {p.unit}' if p.unit else ''
        rows.append(f'| `{p.name}` | {p.kind} | `{p.default!r}`{unit} | {cell(p.range_text())} | '
                    f'{_CHANGE_CELL[p.change]} | {cell(p.description)} |')
    return '\n'.join(rows)


def markdown_tables() -> str:
    """Every node's table under a heading (the generated section of doc/parameters.md)."""
    return '\n\n'.join(f'### {name}\n\n{markdown_table(table)}'
                       for name, table in TABLES.items()) + '\n'


# --------------------------------------------------------------------------- config/cglp.yaml

_YAML_HEAD = """\
# cglp ROS 2 parameters: documented defaults of every node.
#
#   ros2 run cglp_ros controller --ros-args --params-file config/cglp.yaml
#   bringup --ros-args --params-file config/cglp.yaml -p controller:gamma:=0.2
#
# Keys are node names in any namespace (/**/controller, /**/stage_sim, ...: so
# the file reaches the nodes of every axis, /axis1/controller too); "/**"
# applies to all of them.  A node's key here wins over a plain -p NAME:=VALUE;
# on top of this file override with -p NODE:NAME:=VALUE (root namespace) or a
# second file keyed by the full node name (/axis1/controller:), as the launch
# file does.  Every value here
# is the built-in default, so the file documents; edit a copy.  Units are SI
# (m, s, V, Hz).  Doubles need a decimal point (ROS parameters are strictly
# typed).  "dynamic" parameters may be changed while running (ros2 param set);
# "set before configure" ones while the controller is unconfigured or inactive
# (they take effect at the next configure); the others are read-only for the
# life of the node: restart it to change them.
# Generated by: python -m cglp_ros.params --yaml > config/cglp.yaml
"""


def _yaml_value(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        r = repr(v)
        return r if any(c in r for c in '.en') else r + '.0'
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_yaml_value(x) for x in v) + ']'
    return str(v)


#: The per-node keys of config/cglp.yaml: a node of that name in any namespace.
NODE_KEY_PREFIX = '/**/'

_YAML_TAG = {RUNNING: 'dynamic', CONFIGURE: 'set before configure', RESTART: ''}


def _yaml_param(p: Param, commented: bool = False, value=None, when: bool = True) -> list[str]:
    tags = ', '.join(x for x in (p.range_text(), p.unit, _YAML_TAG[p.change] if when else '')
                     if x)
    v = p.default if value is None else value
    return [f'    # {p.description}' + (f' ({tags})' if tags else ''),
            f'    {"# " if commented else ""}{p.name}: {_yaml_value(v)}']


def yaml_text() -> str:
    """
    Return the text of ``config/cglp.yaml``.

    Every node's parameters with their documentation.
    """
    common = {p.name for p in _common(RUNNING)} | {'duration'}
    out = [_YAML_HEAD, '/**:', '  ros__parameters:']
    for p in _common(RUNNING):
        out += _yaml_param(p, when=False)       # when they may change differs per node
    # one run length for every node (stage and controller: the run ends after it;
    # trajectory: its length); in the node tables 0 means unlimited for the stage
    out += ['    # run length: the stage stops (lockstep) and the controller ends the run after '
            'round(duration fs) samples; the trajectory is this long (s; stage/controller: 0 = '
            'unlimited)', '    duration: 2.0']
    spyder = preset_defaults('spyder')
    for name, table in TABLES.items():
        out += ['', f'{NODE_KEY_PREFIX}{name}:', '  ros__parameters:']
        first_effect = True
        for p in table:
            # the identifier's record is its own length, not the run length of the others
            if p.name in common and name != 'recorder' \
                    and not (name == 'identifier' and p.name == 'duration'):
                continue
            if name == 'stage_sim' and p.name in STAGE_EFFECTS:
                if first_effect:
                    out.append("    # --- effects: each defaults to the preset's value; "
                               'uncomment to override (values shown: spyder)')
                    first_effect = False
                out += _yaml_param(p, commented=True, value=spyder[p.name])
            else:
                out += _yaml_param(p)
    return '\n'.join(out) + '\n'


if __name__ == '__main__':
    import sys
    if sys.argv[1:] == ['--yaml']:
        sys.stdout.write(yaml_text())
    elif sys.argv[1:] == ['--markdown']:
        sys.stdout.write(markdown_tables())
    else:
        print('usage: python -m cglp_ros.params --yaml | --markdown', file=sys.stderr)
        sys.exit(2)


# --------------------------------------------------------------------------- typed snapshots

_PY_TYPES = {'bool': bool, 'int': int, 'double': float, 'string': str,
             'string_array': tuple}
_SNAPSHOT_CLASSES: dict = {}


def snapshot_class(table, name: str):
    """
    Return the frozen dataclass with one typed field per parameter of ``table`` (cached).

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
    """
    Return a frozen, typed snapshot of ``values`` for the parameters of ``table``.

    ``values`` as :func:`declare_all` or :func:`check_update` return them.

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
