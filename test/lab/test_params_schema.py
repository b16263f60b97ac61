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
One parameter schema: CLI flags, doc/parameters.md, choice lists and lifecycle rules follow it.

The command-line flags that mirror a ROS parameter are listed here by hand
(which flag stands for which parameter is the independent fact); the test then
drives the real argparse parsers at the edges of each parameter's range and
compares what they accept with the range written in the schema.  A flag that
drifts (its own range, its own choices, another default) fails.
"""
from __future__ import annotations

import argparse
import ast
import math
from pathlib import Path
import re

from cglp_ros import params as P
import pytest

ROOT = Path(__file__).resolve().parents[2]
SAME = object()          # the flag's default is the parameter's default

#: Arguments that make each subcommand parse, before the flag under test.
BASE_ARGS = {
    'design': ['design', 'ri', '--gamma=0.5'],
    'stability': ['stability', 'ri', '--gamma=0.5'],
    'simulate': ['simulate', 'ri', '--gamma=0.5', '--test=tracking'],
    'df': ['df', 'ci', '--freq-hz', '10'],
    'frf': ['frf', 'ci'],
    'trajectory': ['trajectory', '--triangle'],
    'experiment': ['experiment'],
    'tune': ['tune', 'cglp-gfore'],
    'study-reset': ['study-reset'],
    'identify': ['identify'],
    'predict': ['predict', 'ri', '--gamma=0.5', '--freq-hz', '10'],
    'recorder': [],
}

_DESIGN_FLAGS = [
    # (flag, node, parameter, default of the flag)
    ('--gamma', 'controller', 'gamma', None),        # None: required unless linear
    ('--beta', 'controller', 'beta', SAME),
    ('--goal', 'controller', 'goal', SAME),
    ('--wc-hz', 'controller', 'wc_hz', SAME),
    ('--ref-scale', 'controller', 'ref_scale', SAME),
    ('--pm-deg', 'controller', 'pm_deg', None),      # None: use --ref-scale
    ('--wr-ratio', 'controller', 'wr_ratio', SAME),
    ('--wf-ratio', 'controller', 'wf_ratio', SAME),
    ('--scale-rule', 'controller', 'scale_rule', SAME),
]

#: (command, flag, node, parameter, default): every flag that mirrors a parameter.
MIRRORS = [(cmd, *flag) for cmd in ('design', 'stability', 'simulate', 'predict')
           for flag in [('ELEMENT', 'controller', 'element', None), *_DESIGN_FLAGS]]
MIRRORS += [
    ('simulate', '--test', 'trajectory', 'test', None),          # required
    ('identify', '--excitation', 'identifier', 'excitation', SAME),
    ('identify', '--amplitude', 'identifier', 'amplitude', None),    # None: automatic
    ('identify', '--f-min-hz', 'identifier', 'f_min_hz', SAME),
    ('identify', '--f-max-hz', 'identifier', 'f_max_hz', SAME),
    ('identify', '--duration', 'identifier', 'duration', SAME),
    ('identify', '--points', 'identifier', 'points', SAME),
    ('identify', '--seed', 'identifier', 'seed', None),   # None: not given (refused unless noise)
    ('simulate', '--anti-windup', 'controller', 'anti_windup', SAME),
    ('simulate', '--stage', 'stage_sim', 'preset', 'nominal'),   # the model the DF describes
    ('simulate', '--saturation', 'stage_sim', 'saturation', None),   # None: the preset's
    ('experiment', '--stage', 'stage_sim', 'preset', SAME),
    ('experiment', '--scale-rule', 'controller', 'scale_rule', SAME),
    ('experiment', '--saturation', 'stage_sim', 'saturation', None),
    ('tune', '--saturation', 'stage_sim', 'saturation', None),
    ('study-reset', '--saturation', 'stage_sim', 'saturation', 10.0),   # the fidelity case
    ('study-reset', '--stage', 'stage_sim', 'preset', 'spyder'),
    ('tune', '--goal', 'controller', 'goal', SAME),
    ('df', '--gamma', 'controller', 'gamma', 0.0),
    ('df', '--beta', 'controller', 'beta', SAME),
    ('frf', '--gamma', 'controller', 'gamma', 0.0),
    ('frf', '--beta', 'controller', 'beta', SAME),
    ('frf', '--method', 'controller', 'discretization', SAME),
    ('trajectory', '--period', 'trajectory', 'period', None),   # None: from --v
    # the reset variant of the controller that runs (issue 14)
    *[(cmd, '--' + name.replace('_', '-'), 'controller', name, SAME)
      for cmd in ('simulate', 'experiment', 'predict')
      for name in ('reset_band', 'reset_min_interval', 'reset_filter_hz')],
    # the recorder node's own flags: None = "not given", the ROS parameter decides
    ('recorder', '--storage', 'recorder', 'storage', None),
    ('recorder', '--max-bag-duration', 'recorder', 'max_bag_duration', None),
    ('recorder', '--max-bag-size', 'recorder', 'max_bag_size', None),
    ('recorder', '--stamp-source', 'recorder', 'stamp_source', None),
]

#: Flags whose destination is named like a parameter but mean something else.
NOT_MIRRORS = {
    ('df', 'element'): 'a reset element (cglp_core.sim.frf), not a controller family',
    ('frf', 'element'): 'a reset element (cglp_core.sim.frf), not a controller family',
    ('simulate', 'duration'): 'the offline run length (ExperimentConfig checks it)',
    ('experiment', 'duration'): 'seconds per run of the sweep, (0.2, 600]',
    ('frf', 'duration'): 'chirp/noise excitation length',
    ('frf', 'amplitude'): 'excitation amplitude, not the triangle amplitude',
    ('identify', 'closed_loop'): 'a switch (store_true) for the bool parameter',
    # named like the identifier's parameters, but the reset-element FRF's and the runs' own
    ('frf', 'f_min_hz'): 'the reset-element FRF band (cglp_core.sim.frf)',
    ('frf', 'f_max_hz'): 'the reset-element FRF band (cglp_core.sim.frf)',
    ('frf', 'points'): 'the reset-element FRF frequencies',
    ('frf', 'excitation'): 'stepped-sine | chirp | noise of a reset element',
    ('frf', 'seed'): 'the reset-element noise seed',
    ('simulate', 'seed'): 'the experiment seed (injected noise), not an excitation seed',
    ('experiment', 'seed'): 'the experiment seed (injected noise), not an excitation seed',
    ('tune', 'seed'): 'the sampler and experiment seed',
    ('recorder', 'topics'): 'TOPIC[=TYPE] words, checked by the recorder as the parameter is',
    # --design-file is a path the command reads (cglp_core.design_file checks it), as the
    # controller's design_file parameter is; there is no range to mirror
    ('design', 'design_file'): 'a path, checked by cglp_core.design_file when read',
    ('simulate', 'design_file'): 'a path, checked by cglp_core.design_file when read',
    ('experiment', 'design_file'): 'a path, checked by cglp_core.design_file when read',
    ('tune', 'element'): 'the tunable elements (SWEEP_ELEMENTS): linear has nothing to tune',
    ('tune', 'duration'): 'seconds per tuning experiment (cglp_ros.lab.tune checks it)',
    ('study-reset', 'duration'): 'seconds per run of the study, (0.2, 600]',
    ('tune', 'storage'): 'an optuna storage URL, not the recorder storage plugin',
}


def _parsers():
    from cglp_ros.cli import build_parser
    from cglp_ros.nodes.recorder import build_parser as recorder_parser
    cli = build_parser()
    sub = next(a for a in cli._actions if isinstance(a, argparse._SubParsersAction))
    return cli, dict(sub.choices), recorder_parser()


@pytest.fixture(scope='module')
def parsers():
    return _parsers()


def _parse(parsers, command, *extra, element=None):
    """
    Return the namespace, or None when the parser refuses (exit status 2).

    ``element`` replaces the positional ELEMENT of the base arguments.
    """
    cli, _, recorder = parsers
    base = list(BASE_ARGS[command])
    if element is not None:
        base[1] = element
    parser, argv = (recorder, list(extra)) if command == 'recorder' else \
        (cli, base + list(extra))
    try:
        return parser.parse_args(argv)
    except SystemExit as exc:
        assert exc.code == 2
        return None


def _action(parsers, command, flag):
    _, subs, recorder = parsers
    parser = recorder if command == 'recorder' else subs[command]
    if not flag.startswith('-'):                    # a positional, by its dest
        return next(a for a in parser._actions if a.dest == flag.lower())
    return next(a for a in parser._actions if flag in a.option_strings)


def _in_range(p: P.Param, value: float, unset_allowed: bool) -> bool:
    """Apply the range as written in the schema, here (not by the schema's own code)."""
    if math.isnan(value):
        return False
    if p.lo is not None and (value < p.lo or (p.lo_open and value == p.lo)):
        return False
    if p.hi is not None and value > p.hi:
        return False
    if not unset_allowed and p.unset is not None and value == p.unset:
        return False
    if p.name == 'max_bag_duration' and 0 < value < 0.01:  # documented: 0 or 0.01..1 day
        return False
    if p.name == 'max_bag_size' and 0 < value < 4096:      # documented: 0 or 4096..1 TB
        return False
    return True


def _probes(p: P.Param) -> list[float]:
    lo = -1e300 if p.lo is None else p.lo
    hi = 1e300 if p.hi is None else p.hi
    values = [lo, hi, (lo + hi) / 2, math.nextafter(lo, -math.inf),
              math.nextafter(hi, math.inf), lo - 1, hi + 1, math.inf, -math.inf, math.nan]
    if p.kind == 'int':
        values = [int(v) for v in values if math.isfinite(v)]
    return values


@pytest.mark.parametrize('command, flag, node, name, default', MIRRORS,
                         ids=[f'{m[0]} {m[1]}' for m in MIRRORS])
def test_cli_flag_mirrors_its_parameter(parsers, command, flag, node, name, default):
    p = P.by_name(P.TABLES[node])[name]
    action = _action(parsers, command, flag)
    expected_default = p.default if default is SAME else default
    assert action.default == expected_default, f'{flag} default drifted from {node}.{name}'
    if p.choices:
        assert tuple(action.choices) == tuple(p.choices), f'{flag} choices drifted'
        positional = not flag.startswith('-')
        for choice in (*p.choices, 'no-such-choice'):
            args = _parse(parsers, command, element=choice) if positional else \
                _parse(parsers, command, f'{flag}={choice}')
            if choice in p.choices:
                assert getattr(args, action.dest) == choice
            else:
                assert args is None, f'{flag} accepts a value {node}.{name} refuses'
        return
    assert p.kind in ('double', 'int'), p.kind
    unset_allowed = expected_default is not None
    for value in _probes(p):
        text = repr(value) if isinstance(value, float) else str(value)
        args = _parse(parsers, command, f'{flag}={text}')
        accepted = args is not None
        assert accepted == _in_range(p, float(value), unset_allowed), \
            f'{flag}={text}: {"accepted" if accepted else "refused"}, but {node}.{name} ' \
            f'has range {p.range_text(not unset_allowed)}'
        if accepted:
            assert getattr(args, action.dest) == value


def test_every_flag_named_like_a_parameter_is_accounted_for(parsers):
    """A new flag named like a parameter must mirror it (or say here why not)."""
    names = {p.name for table in P.TABLES.values() for p in table}
    mirrored = {(m[0], _action(parsers, m[0], m[1]).dest) for m in MIRRORS}
    _, subs, recorder = parsers
    unlisted = []
    for command, parser in [*subs.items(), ('recorder', recorder)]:
        for action in parser._actions:
            key = (command, action.dest)
            if action.dest in names and key not in mirrored and key not in NOT_MIRRORS:
                unlisted.append(key)
    assert not unlisted, f'flags named like a parameter but not checked against it: {unlisted}'


def test_a_flag_out_of_the_parameter_range_is_one_line_naming_it(capsys):
    from cglp_ros.cli import main
    with pytest.raises(SystemExit) as exc:
        main(['design', 'ri', '--gamma', '0.5', '--wc-hz', '6000'])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and '--wc-hz' in err and '(0, 5000] Hz' in err


# --------------------------------------------------------------------------- choices

def test_choice_lists_are_the_core_constants():
    """The schema holds the core's tuples themselves: one list, one order."""
    from cglp_core.design import GOALS, SCALE_RULES
    from cglp_core.model.controllers import ELEMENTS
    from cglp_core.runtime.controller import ANTI_WINDUP, BACKENDS
    from cglp_core.runtime.discretize import METHODS
    from cglp_core.sim.experiment import TESTS
    from stage_sim.physics import INTEGRATORS
    from stage_sim.presets import PRESETS
    c, s, t = (P.by_name(x) for x in (P.CONTROLLER, P.STAGE, P.TRAJECTORY))
    assert c['element'].choices == ELEMENTS
    assert c['goal'].choices == GOALS
    assert c['scale_rule'].choices == SCALE_RULES
    assert c['anti_windup'].choices == ANTI_WINDUP
    assert c['backend'].choices == BACKENDS
    assert c['discretization'].choices == METHODS
    assert t['test'].choices == TESTS
    assert s['integrator'].choices == INTEGRATORS
    assert s['preset'].choices == tuple(PRESETS)


def _string_tuples(path: Path):
    """Every tuple literal of two or more strings in a module, with its line."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Tuple) and len(node.elts) >= 2 and all(
                isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.elts):
            yield node.lineno, tuple(e.value for e in node.elts)


def test_no_module_above_the_core_copies_a_core_choice_list():
    """ELEMENTS, TESTS, ... are imported above the core, never written out again."""
    from cglp_core.design import GOALS, SCALE_RULES, SWEEP_ELEMENTS
    from cglp_core.model.controllers import ELEMENTS
    from cglp_core.runtime.controller import ANTI_WINDUP, BACKENDS
    from cglp_core.sim.experiment import TESTS
    from stage_sim.physics import INTEGRATORS
    core = {frozenset(c): name for c, name in (
        (ELEMENTS, 'ELEMENTS'), (SWEEP_ELEMENTS, 'SWEEP_ELEMENTS'), (GOALS, 'GOALS'),
        (SCALE_RULES, 'SCALE_RULES'), (ANTI_WINDUP, 'ANTI_WINDUP'), (BACKENDS, 'BACKENDS'),
        (TESTS, 'TESTS'), (INTEGRATORS, 'INTEGRATORS'))}
    copies = [f'{path.relative_to(ROOT)}:{line} {values} (= {core[frozenset(values)]})'
              for path in sorted((ROOT / 'cglp_ros').rglob('*.py'))
              for line, values in _string_tuples(path) if frozenset(values) in core]
    assert not copies, copies


# --------------------------------------------------------------------------- lifecycle

class _Set:
    """What rclpy hands the set-parameters callback: a name and a value."""

    def __init__(self, name, value):
        self.name, self.value = name, value


def test_configure_parameters_change_only_while_not_active():
    current = {p.name: p.default for p in P.CONTROLLER}
    new, reason = P.check_update(P.CONTROLLER, current, [_Set('element', 'ri')])
    assert new is current and 'element is read-only while the node is active' in reason
    new, reason = P.check_update(P.CONTROLLER, current, [_Set('element', 'ri'),
                                                         _Set('wc_hz', 150.0)],
                                 configurable=True)
    assert reason is None and (new['element'], new['wc_hz']) == ('ri', 150.0)
    # a running parameter changes in every state; a same-value set is no change
    new, reason = P.check_update(P.CONTROLLER, current, [_Set('gamma', 0.2),
                                                         _Set('element', 'cglp-gfore')])
    assert reason is None and new['gamma'] == 0.2
    # the range still applies while configurable
    _, reason = P.check_update(P.CONTROLLER, current, [_Set('wc_hz', 6000.0)],
                               configurable=True)
    assert reason.startswith('wc_hz: 6000 is out of range (0, 5000]')


def test_descriptors_say_when_and_why():
    pytest.importorskip('rcl_interfaces')
    for node, table in P.TABLES.items():
        for p in table:
            d = p.descriptor()
            assert d.read_only == (p.change == P.RESTART), (node, p.name)
            if d.read_only:
                assert 'read-only: ' in d.description and p.why_fixed in d.description
            elif p.change == P.CONFIGURE:
                assert 'unconfigured or inactive' in d.description
    controller = P.by_name(P.CONTROLLER)
    # what the controller reads in on_configure is settable between configures
    for name in ('element', 'gamma', 'beta', 'wc_hz', 'pm_deg', 'ref_scale', 'goal',
                 'scale_rule', 'u_min', 'u_max', 'noise_amplitude', 'noise_seed'):
        assert not controller[name].read_only, name
    assert [p.name for p in P.CONTROLLER if p.read_only] == ['autostart']


def test_recorder_max_bag_duration_takes_an_integer_and_refuses_tiny_files():
    p = P.by_name(P.RECORDER)['max_bag_duration']
    assert P.check_value(p, 2) is None and P.check_value(p, 0.0) is None
    assert 'max_bag_duration: 0.005 is out of range' in P.check_value(p, 0.005)
    assert 'out of range [0, 86400]' in P.check_value(p, 1e5)
    size = P.by_name(P.RECORDER)['max_bag_size']
    assert P.check_value(size, 0) is None and P.check_value(size, 4096) is None
    assert 'max_bag_size: 100 is out of range: 0 (no splitting by size) or 4096' in \
        P.check_value(size, 100)
    assert 'is not an integer' in P.check_value(size, 1.5e6)


def test_recorder_node_declares_the_schema(ros_context, tmp_path):
    from cglp_ros.nodes.recorder import RecorderNode
    from rclpy.parameter import Parameter
    node = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter('bag_path', value=str(tmp_path / 'bag')),
        Parameter('max_bag_duration', value=2)])        # an integer is accepted
    try:
        for p in P.RECORDER:
            descriptor = node.describe_parameter(p.name)
            assert descriptor.read_only and descriptor.description.startswith(p.description)
        assert node.recorder.max_bag_duration == 2.0
        descriptor = node.describe_parameter('storage')
        assert descriptor.read_only and 'one of: mcap, sqlite3' in \
            descriptor.additional_constraints
    finally:
        node.destroy_node()


# --------------------------------------------------------------------------- documents

def test_readme_parameter_tables_are_generated_from_the_schema():
    text = (ROOT / 'doc' / 'parameters.md').read_text()
    m = re.search(r'<!-- parameters: generated .*? -->\n\n(.*?)\n<!-- end parameters -->', text,
                  flags=re.S)
    assert m, 'doc/parameters.md has no generated parameter section'
    assert m.group(1) == P.markdown_tables(), \
        'regenerate the tables of doc/parameters.md: python -m cglp_ros.params --markdown'


def test_config_yaml_documents_the_recorder_too():
    import yaml
    data = yaml.safe_load((ROOT / 'config' / 'cglp.yaml').read_text())
    recorder = data[P.NODE_KEY_PREFIX + 'recorder']['ros__parameters']
    assert set(recorder) == {p.name for p in P.RECORDER}
    for p in P.RECORDER:
        assert recorder[p.name] == p.default, p.name
