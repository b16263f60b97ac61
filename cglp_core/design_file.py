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
Design files: the numbers of one :class:`~cglp_core.design.Design` as versioned JSON.

A design file pins a controller down by its *design numbers* (gain, scale,
corners, reset value, ...), not by the procedure that found them, so loading
it rebuilds exactly the same controller on any machine, whatever plant or
tuner produced it.  ``cglp tune`` writes one; ``cglp design|simulate|experiment
--design-file FILE`` and the controller node's ``design_file`` parameter read
it.

Format (``schema_version`` 1)::

    {
      "schema": "cglp-design",
      "schema_version": 1,
      "element": "cglp-gsore",
      "design": {"gamma": ..., "beta": ..., "alpha": ..., "scale_a": ..., "kp": ...,
                 "wc": ... (rad/s), "wr_ratio": ..., "wf_ratio": ...,
                 "goal": "tracking", "scale_rule": "margin",
                 "phase_lead_deg": ..., "pm_deg": ..., "target_pm_deg": ...,
                 "g_pre_db": ...},
      "source": {...}            # free-form provenance (the tuner's settings, costs)
    }

The element sits at the top level because a file is refused when it is
loaded for another element (a CgLp-GSORE's numbers mean nothing to a
CgLp-GFORE).  JSON floats are written with ``repr`` precision, so a file
round-trips bit for bit.  A reader refuses a schema version it does not know,
with the reason, rather than guessing at fields whose meaning may have
changed.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from cglp_core.design import Design, SCALE_RULES
from cglp_core.errors import InputError
from cglp_core.model.controllers import ELEMENTS

__all__ = ['SCHEMA', 'SCHEMA_VERSION', 'design_to_json', 'design_from_json',
           'save_design_file', 'load_design_file']

#: Identifies a cglp design file (a JSON object with this ``schema``).
SCHEMA = 'cglp-design'
#: The version this module writes; it reads exactly the versions in ``_READABLE``.
SCHEMA_VERSION = 1
_READABLE = (1,)
_GOALS = ('tracking', 'bandwidth')
#: Numbers of ``design``; the controller is rebuilt from the first eight, the rest
#: say what the design achieved (kept so a loaded Design reports the same).
_NUMBERS = ('gamma', 'beta', 'alpha', 'scale_a', 'kp', 'wc', 'wr_ratio', 'wf_ratio',
            'phase_lead_deg', 'pm_deg', 'target_pm_deg', 'g_pre_db')
#: Numbers that must be finite and > 0 for the controller to exist.
_POSITIVE = ('beta', 'alpha', 'scale_a', 'kp', 'wc', 'wr_ratio', 'wf_ratio')


def design_to_json(design: Design, source: dict | None = None) -> dict:
    """
    Build the design-file object of ``design`` (see the module docstring).

    Parameters
    ----------
    design : Design
        The design to write.
    source : dict, optional
        Provenance stored under ``"source"`` (must be JSON-serialisable).

    Returns
    -------
    dict

    """
    numbers = {name: float(getattr(design, name)) for name in _NUMBERS}
    numbers.update(goal=design.goal, scale_rule=design.scale_rule)
    out = {'schema': SCHEMA, 'schema_version': SCHEMA_VERSION, 'element': design.element,
           'design': numbers}
    if source is not None:
        out['source'] = source
    return out


def _finite(numbers: dict, name: str, origin: str) -> float:
    value = numbers.get(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f'{origin}: design.{name} must be a number, got {value!r}')
    # NaN is allowed only where a design may not have the figure (pm_deg without crossover)
    if not math.isfinite(value) and name not in ('pm_deg', 'target_pm_deg', 'g_pre_db',
                                                 'phase_lead_deg'):
        raise InputError(f'{origin}: design.{name} must be finite, got {value!r}')
    return float(value)


def design_from_json(data, element: str | None = None, origin: str = 'design file') -> Design:
    """
    Read the :class:`Design` a design-file object describes; its controller rebuilt.

    Parameters
    ----------
    data : dict
        A design-file object (:func:`design_to_json`).
    element : str, optional
        The element the caller expects; a file of another element is refused.
    origin : str
        Names the file in messages.

    Raises
    ------
    InputError
        Not a design file, an unknown schema version, another element, or a
        missing or invalid number -- one line naming ``origin`` and the reason.

    """
    if not isinstance(data, dict) or data.get('schema') != SCHEMA:
        got = data.get('schema') if isinstance(data, dict) else type(data).__name__
        raise InputError(f'{origin}: not a cglp design file (schema must be {SCHEMA!r}, '
                         f'got {got!r})')
    version = data.get('schema_version')
    if version not in _READABLE or isinstance(version, bool):
        raise InputError(f'{origin}: schema_version {version!r} is not supported: this cglp '
                         f'reads version {", ".join(map(str, _READABLE))} (a newer cglp '
                         'wrote it, or it is damaged)')
    kind = data.get('element')
    if kind not in ELEMENTS:
        raise InputError(f'{origin}: element must be one of {", ".join(ELEMENTS)}, got {kind!r}')
    if element is not None and kind != element:
        raise InputError(f'{origin}: it is a design of {kind}, not of {element}; its numbers '
                         f'do not describe a {element} controller')
    numbers = data.get('design')
    if not isinstance(numbers, dict):
        raise InputError(f'{origin}: "design" must be an object of design numbers')
    values = {name: _finite(numbers, name, origin) for name in _NUMBERS}
    for name in _POSITIVE:
        if not values[name] > 0.0:
            raise InputError(f'{origin}: design.{name} must be > 0, got {values[name]!r}')
    if not -1.0 < values['gamma'] <= 1.0:
        raise InputError(f'{origin}: design.gamma must lie in (-1, 1], got {values["gamma"]!r}')
    if not values['wf_ratio'] > values['wr_ratio']:
        raise InputError(f'{origin}: design.wf_ratio must exceed wr_ratio, got '
                         f'{values["wf_ratio"]!r} <= {values["wr_ratio"]!r}')
    goal, rule = numbers.get('goal'), numbers.get('scale_rule')
    if goal not in _GOALS:
        raise InputError(f'{origin}: design.goal must be one of {", ".join(_GOALS)}, '
                         f'got {goal!r}')
    if rule not in SCALE_RULES:
        raise InputError(f'{origin}: design.scale_rule must be one of '
                         f'{", ".join(SCALE_RULES)}, got {rule!r}')
    skeleton = Design(element=kind, controller=None, goal=goal, scale_rule=rule, **values)
    try:
        controller = skeleton.rebuild()
    except (OverflowError, ZeroDivisionError) as exc:
        # finite numbers whose controller is not (a crossover at 1e300 rad/s)
        raise InputError(f'{origin}: the design numbers give no finite controller ({exc}); '
                         f'design.wc = {values["wc"]!r} rad/s') from None
    return Design(element=kind, controller=controller, goal=goal, scale_rule=rule, **values)


def save_design_file(design: Design, path, source: dict | None = None) -> Path:
    """Write ``design`` as a design file at ``path``; returns the path."""
    path = Path(path)
    path.write_text(json.dumps(design_to_json(design, source), indent=2) + '\n')
    return path


def load_design_file(path, element: str | None = None) -> Design:
    """
    Read a design file (:func:`design_from_json`); ``element`` as there.

    Raises
    ------
    InputError
        Unreadable file, invalid JSON, or any reason :func:`design_from_json`
        gives; the message starts with the path.

    """
    if Path(path).exists() and not Path(path).is_file():    # a FIFO would block the read
        raise InputError(f'{path}: not a regular file (a design file is JSON text)')
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise InputError(f'{path}: cannot read the design file ({exc.strerror or exc})') from None
    except UnicodeDecodeError:
        raise InputError(f'{path}: not a text file (a design file is JSON text)') from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f'{path}: not JSON ({exc.msg} at line {exc.lineno})') from None
    return design_from_json(data, element, origin=str(path))
