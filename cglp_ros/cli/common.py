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
Argument parsing shared by the commands that design a controller.

``cglp design``, ``cglp simulate`` and the experiment commands take the same
design flags::

    ELEMENT                      linear | ri | cglp-gfore | cglp-gsore
    --gamma G                    reset value in (-1, 1] (required unless linear)
    --beta B                     GSORE damping in [0.001, 10] (default 1)
    --goal tracking|bandwidth    same crossover and PM as the reference, or
                                 same G_pre and PM (more bandwidth)
    --wc-hz F                    reference crossover in (0, 5000] Hz (default 100)
    --ref-scale A | --pm-deg P   reference PID: lead-lag scale a (default 2.9)
                                 or the phase margin to solve a for
    --wr-ratio, --wf-ratio       CgLp corners relative to wc (default 1, 10)
    --scale-rule paper|margin    lead-lag scale rule (cglp_core.design; default
                                 paper, the seed's Table I)

Each flag mirrors the controller parameter of the same name in
:mod:`cglp_ros.params` (range, choices, default: ``--wc-hz`` accepts what
``wc_hz`` accepts, (0, 5000] Hz); a value outside is refused while parsing,
one line naming the flag, exit status 2.  Use :func:`add_design_arguments` on
a sub-parser and :func:`design_from_args` on the parsed namespace; the latter
checks the rules between flags and raises ``ParameterError`` naming the flag.
"""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from cglp_core.errors import CglpError, ParameterError
from cglp_ros import params as P

#: The most samples one command computes: a few float64 arrays of this length stay
#: within a few hundred MB (2000 s at 10 kHz), and such a run takes minutes, not days.
MAX_SAMPLES = 20_000_000

#: The controller parameters the design flags mirror (same range, choices, default).
_CONTROLLER = P.by_name(P.CONTROLLER)
ELEMENT_CHOICES = _CONTROLLER['element'].choices


def add_design_arguments(parser: argparse.ArgumentParser, element: bool = True) -> None:
    """
    Add the design flags (and the positional ``element`` unless ``element=False``).

    Each flag mirrors the controller parameter of the same name
    (:mod:`cglp_ros.params`): the same range, choices and default, checked
    while parsing, so a value the node would refuse is refused here too.
    """
    c = _CONTROLLER
    if element:
        parser.add_argument('element', choices=ELEMENT_CHOICES, metavar='ELEMENT',
                            help=f'controller: {" | ".join(ELEMENT_CHOICES)}')
    group = parser.add_argument_group('design')
    P.add_flag(group, c['gamma'], default=None,
               help='reset value (required unless ELEMENT is linear)')
    P.add_flag(group, c['beta'], help='GSORE damping')
    P.add_flag(group, c['goal'], help='tracking: same crossover and phase margin as the '
               'reference; bandwidth: same G_pre and phase margin')
    P.add_flag(group, c['wc_hz'], help='reference crossover frequency')
    ref = group.add_mutually_exclusive_group()
    P.add_flag(ref, c['ref_scale'], help='reference PID lead-lag scale a')
    P.add_flag(ref, c['pm_deg'], default=None,
               help='reference phase margin (solves a instead of --ref-scale)')
    P.add_flag(group, c['wr_ratio'], help='CgLp corner wr / wc')
    P.add_flag(group, c['wf_ratio'], help='CgLp lead pole wf / wc (must exceed --wr-ratio)')
    add_scale_rule_argument(group)


def add_element_arguments(parser, elements) -> None:
    """
    ELEMENT, ``--gamma``, ``--beta``, ``--wr-hz``, ``--wf-hz`` of one reset element (df, frf).

    ``--gamma`` and ``--beta`` have the ranges of the controller parameters of
    the same name (the same element); ``--gamma`` defaults to 0 here.
    """
    c = _CONTROLLER
    parser.add_argument('element', choices=elements, metavar='ELEMENT',
                        help=f'reset element: {" | ".join(elements)}')
    P.add_flag(parser, c['gamma'], default=0.0, help='reset value')
    P.add_flag(parser, c['beta'], help='damping of second-order elements')
    parser.add_argument('--wr-hz', type=FREQUENCY_HZ, default=100.0,
                        help='corner wr, Hz (default 100)')
    parser.add_argument('--wf-hz', type=FREQUENCY_HZ, default=None,
                        help='CgLp lead pole, Hz (default 10 wr)')


def plot_path(text: str) -> str:
    """
    Argparse ``type=`` of ``--plot``: the file to write, checked before any work is done.

    Exactly the path given; ``.png`` is added only when it has no suffix.  The
    directory must exist and be writable, and the suffix must be a format
    matplotlib writes.

    Raises
    ------
    argparse.ArgumentTypeError
        Naming the path and what is wrong (argparse: one line, exit status 2).

    """
    path = Path(text)
    if path.is_dir() or not path.name:
        raise argparse.ArgumentTypeError(f'{text} is a directory; give a file name')
    if not path.suffix:
        path = path.with_suffix('.png')
    if path.is_dir():
        raise argparse.ArgumentTypeError(f'{path} is a directory; give a file name')
    parent = path.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f'{path}: directory {parent} does not exist')
    if not os.access(parent, os.W_OK | os.X_OK) or (path.exists()
                                                    and not os.access(path, os.W_OK)):
        raise argparse.ArgumentTypeError(f'{path}: not writable')
    writable_file(path, argparse.ArgumentTypeError)
    if path.suffix.lower() != '.png':
        from matplotlib.backend_bases import FigureCanvasBase
        formats = FigureCanvasBase.get_supported_filetypes()
        if path.suffix.lower().lstrip('.') not in formats:
            raise argparse.ArgumentTypeError(
                f'{path}: matplotlib cannot write {path.suffix!r} files; use one of '
                f'{", ".join("." + f for f in sorted(formats))}')
    return str(path)


def writable_file(path: Path, error=None) -> None:
    """
    Check that ``path`` can be written by opening it; a file created here is removed again.

    ``os.access`` says yes to root everywhere, also where the file system
    refuses (sysfs, an immutable directory), so the check has to try.

    Raises
    ------
    error (default CliError)
        ``'<path>: not writable (<reason>)'``.

    """
    if error is None:
        from cglp_ros.cli.errors import CliError as error
    existed = path.exists()
    if existed and not path.is_file():      # opening a FIFO would block until a reader came
        raise error(f'{path}: not a regular file')
    try:
        with open(path, 'ab'):
            pass
    except OSError as exc:
        raise error(f'{path}: not writable ({exc.strerror})') from None
    if not existed:
        try:
            path.unlink()
        except OSError:
            pass


def output_file(text: str) -> str:
    """
    Argparse ``type=`` of a file to write (``--out FRF.csv``), checked before any work is done.

    Raises
    ------
    argparse.ArgumentTypeError
        The path is a directory, its directory is missing, or it cannot be written.

    """
    path = Path(text)
    if path.is_dir() or not path.name:
        raise argparse.ArgumentTypeError(f'{text} is a directory; give a file name')
    if not path.parent.is_dir():
        raise argparse.ArgumentTypeError(f'{text}: directory {path.parent} does not exist')
    writable_file(path, argparse.ArgumentTypeError)
    return text


def output_dir(text: str) -> Path:
    """
    Argparse ``type=`` of an output directory (``--out DIR``), checked before any work is done.

    The directory may be missing (it is created with its parents); then its
    nearest existing ancestor must be a directory that can be written.

    Raises
    ------
    argparse.ArgumentTypeError
        Naming the path and what is wrong (argparse: one line, exit status 2).

    """
    import tempfile
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f'{text}: exists and is not a directory')
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise argparse.ArgumentTypeError(f'{text}: {probe} is not a directory')
    try:                        # os.access says yes to root even where writing fails
        fd, name = tempfile.mkstemp(dir=probe, prefix='.cglp-probe-')
    except OSError as exc:
        raise argparse.ArgumentTypeError(f'{text}: {probe} is not writable ({exc.strerror})'
                                         ) from None
    os.close(fd)
    os.unlink(name)
    return path


def add_plot_argument(parser, help: str) -> None:  # noqa: A002 - argparse's keyword
    """``--plot FILE``: checked by :func:`plot_path` while parsing."""
    parser.add_argument('--plot', type=plot_path, metavar='FILE.png',
                        help=f'{help} (.png added when FILE has no suffix)')


def add_scale_rule_argument(parser) -> None:
    """``--scale-rule paper|margin`` (the controller's ``scale_rule``)."""
    P.add_flag(parser, _CONTROLLER['scale_rule'],
               help="lead-lag scale: paper = SPEC step 5 as the seed's Table I (gamma = 1 "
                    'gives the reference a for every element); margin = meet the reference '
                    'phase margin exactly')


def add_saturation_argument(parser) -> None:
    """``--saturation V``: the stage's amplifier limit (stage_sim ``saturation``)."""
    P.add_flag(parser, P.by_name(P.STAGE)['saturation'], default=None, metavar='V',
               help="amplifier limit of the stage (default: the preset's: none on nominal); "
                    'the controller saturates at the same limit')


#: The controller's reset-variant parameters (cglp_core.runtime.controller, "Reset variants").
RESET_VARIANT = ('reset_band', 'reset_min_interval', 'reset_filter_hz')


def add_reset_variant_arguments(parser) -> None:
    """
    ``--reset-band M``, ``--reset-min-interval S``, ``--reset-filter-hz F``.

    They mirror the controller parameters of the same names (range checked
    while parsing: a negative value is one line naming the flag, exit 2).
    """
    group = parser.add_argument_group('reset variant (default: plain zero crossings)')
    for name in RESET_VARIANT:
        P.add_flag(group, _CONTROLLER[name])


def reset_variant_from_args(args) -> dict:
    """``{'reset_band': ..., 'reset_min_interval': ..., 'reset_filter_hz': ...}`` of the flags."""
    return {name: float(getattr(args, name)) for name in RESET_VARIANT}


def add_stage_argument(parser, default: str | None = None,
                       help: str | None = None) -> None:  # noqa: A002 - argparse's keyword
    """``--stage PRESET``: the emulator preset (stage_sim ``preset``)."""
    kw = {} if default is None else {'default': default}
    P.add_flag(parser, P.by_name(P.STAGE)['preset'], '--stage',
               help=help or 'stage emulator preset', **kw)


class number_in:  # noqa: N801 - used like the type name float in add_argument(type=...)
    """
    argparse ``type=``: a finite number in ``[lo, hi]``, else one line giving the range.

    For flags that mirror no parameter; the bounds keep float arithmetic finite
    (a corner at 1e300 Hz overflows the DF), far outside any sensible value.
    """

    def __init__(self, lo: float, hi: float, unit: str = ''):
        self.lo, self.hi, self.unit = lo, hi, unit
        self.__name__ = 'number'

    def __call__(self, text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = None
        if value is None or not self.lo <= value <= self.hi:
            unit = f' {self.unit}' if self.unit else ''
            raise argparse.ArgumentTypeError(f'{text!r} is not a number in '
                                             f'[{self.lo:g}, {self.hi:g}]{unit}')
        return value


#: Frequencies the element tools take, Hz: from a millionth of a hertz to a gigahertz.
FREQUENCY_HZ = number_in(1e-6, 1e9, 'Hz')


def check_samples(n: float, what: str) -> None:
    """
    Refuse a run of ``n`` samples beyond :data:`MAX_SAMPLES` before allocating it.

    ``what`` names the flags that set ``n`` (e.g. ``'--duration 1e12 s at --fs-hz 10000'``).
    """
    if not n <= MAX_SAMPLES:
        raise ParameterError(f'{what} is {n:.3g} samples; the limit is {MAX_SAMPLES:.3g} '
                             f'samples ({MAX_SAMPLES / 1e4:g} s at 10 kHz)')


def saturation_from_args(args) -> float | None:
    """``--saturation``: None (the preset's) or the amplifier limit in V (checked when parsed)."""
    return getattr(args, 'saturation', None)


#: Design flags that only some controllers have: flag -> (elements, what it is).
_APPLIES_TO = {
    '--gamma': (tuple(e for e in ELEMENT_CHOICES if e != 'linear'), 'the reset value'),
    '--beta': (('cglp-gsore',), 'the damping of the second-order CgLp'),
    '--wr-ratio': (tuple(e for e in ELEMENT_CHOICES if e.startswith('cglp')), 'the CgLp corner'),
    '--wf-ratio': (tuple(e for e in ELEMENT_CHOICES if e.startswith('cglp')),
                   'the CgLp lead pole'),
}

#: The flags that design a controller: a design file fixes every one of them.
DESIGN_FLAG_NAMES = ('--gamma', '--beta', '--goal', '--wc-hz', '--ref-scale', '--pm-deg',
                     '--wr-ratio', '--wf-ratio', '--scale-rule')

#: Reset elements (cglp df, cglp frf) with a damping beta, and with a lead pole wf.
DAMPED_ELEMENTS = ('sore', 'gsore', 'cglp-gsore')
LEAD_ELEMENTS = ('cglp-gfore', 'cglp-gsore')


def check_element_flags(args) -> None:
    """
    Refuse ``--beta`` or ``--wf-hz`` for a reset element that has no such parameter.

    Raises
    ------
    ParameterError
        Naming the flag, the element and the elements that take it.

    """
    if '--beta' in P.given_flags(args) and args.element not in DAMPED_ELEMENTS:
        raise ParameterError(f'--beta does not apply to {args.element} (the damping of a '
                             f'second-order element, only for {", ".join(DAMPED_ELEMENTS)})')
    if args.wf_hz is not None and args.element not in LEAD_ELEMENTS:
        raise ParameterError(f'--wf-hz does not apply to {args.element} (the CgLp lead pole, '
                             f'only for {", ".join(LEAD_ELEMENTS)})')


def check_flags_apply(args: argparse.Namespace) -> None:
    """
    Refuse a design flag the chosen ELEMENT does not have (it would be ignored silently).

    Raises
    ------
    ParameterError
        Naming the flag, the element and the elements that take it.

    """
    for flag in sorted(P.given_flags(args) & set(_APPLIES_TO)):
        elements, what = _APPLIES_TO[flag]
        if args.element not in elements:
            raise ParameterError(f'{flag} does not apply to {args.element} ({what}, only for '
                                 f'{", ".join(elements)})')


def design_from_args(args: argparse.Namespace, plant=None, check_applies: bool = True):
    """
    Build the :class:`cglp_core.design.Design` the parsed design flags ask for.

    The ranges are checked while parsing (:func:`add_design_arguments`); the
    rules between flags are checked here.  ``check_applies=False`` lets a
    sweep pass flags that apply to some of its elements only.

    Raises
    ------
    ParameterError
        ``--gamma`` missing, a flag that does not apply to ELEMENT
        (:func:`check_flags_apply`), or ``--wf-ratio`` not above
        ``--wr-ratio``; the flag is named.

    """
    import warnings

    from cglp_core.design import design_from_params
    import numpy as np
    if check_applies:
        check_flags_apply(args)
    element = args.element
    gamma = getattr(args, 'gamma', None)
    if gamma is None and element != 'linear':
        raise ParameterError(f'--gamma is required for {element} '
                             f'(a number in {_CONTROLLER["gamma"].range_text()})')
    if not args.wf_ratio > args.wr_ratio:
        raise ParameterError(f'--wf-ratio ({args.wf_ratio:g}) must exceed --wr-ratio '
                             f'({args.wr_ratio:g})')
    try:
        # a crossover far off the plant's range underflows on the way to the refusal below
        with warnings.catch_warnings(), np.errstate(all='ignore'):
            warnings.simplefilter('ignore', RuntimeWarning)
            return design_from_params(element, gamma, beta=args.beta, wc_hz=args.wc_hz,
                                      pm_deg=args.pm_deg, ref_scale=args.ref_scale,
                                      wr_ratio=args.wr_ratio, wf_ratio=args.wf_ratio,
                                      goal=args.goal, plant=plant,
                                      scale_rule=getattr(args, 'scale_rule', 'paper'))
    except CglpError as exc:
        raise with_flag_names(exc, DESIGN_FLAGS) from None


#: The design parameters' names as the design library writes them -> their flags.
DESIGN_FLAGS = {name: '--' + name.replace('_', '-') for name in
                ('wc_hz', 'ref_scale', 'pm_deg', 'wr_ratio', 'wf_ratio', 'scale_rule',
                 'gamma', 'beta')}


def with_flag_names(exc: CglpError, flags: dict) -> CglpError:
    """
    Return the error with the library's parameter names replaced by the flags that set them.

    Names with an underscore are replaced wherever they occur as a word; plain
    words (``gamma``) only where they start the message (``gamma must lie ...``),
    so prose such as "a CgLp with gamma = 0.5" stays as it is.
    """
    import re
    msg = str(exc)
    for name, flag in flags.items():
        if '_' in name:
            msg = re.sub(rf'(?<![\w-]){name}(?!\w)', flag, msg)
        elif re.match(rf'{name}\b(?! =)', msg):
            msg = flag + msg[len(name):]
    if msg == str(exc):
        return exc
    try:
        return type(exc)(msg)
    except TypeError:               # an error class with another signature
        from cglp_ros.cli.errors import CliError
        return CliError(msg)


#: ``--min-coherence`` without a value.
DEFAULT_MIN_COHERENCE = 0.8


def add_plant_frf_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--plant-frf FRF.csv`` and ``--min-coherence C`` (design on measured FRF data)."""
    group = parser.add_argument_group('plant')
    group.add_argument('--plant-frf', metavar='FRF.csv', default=None,
                       help='design on this measured FRF (freq_hz,re,im,coherence; '
                            '`cglp identify --out`) instead of the stage model')
    group.add_argument('--min-coherence', type=number_in(0.0, 1.0), default=None,
                       help='with --plant-frf: warn when the FRF coherence at wc or at w_high '
                            f'is below this, in [0, 1] (default {DEFAULT_MIN_COHERENCE:g})')


def plant_from_args(args: argparse.Namespace):
    """
    Load the plant ``--plant-frf`` names (:class:`cglp_core.model.frf_data.FRFData`), or None.

    Raises
    ------
    CliError
        The file is unreadable or invalid, or it has fewer than 20 points below
        the crossover ``--wc-hz``: one line naming the file and the problem.

    """
    from cglp_ros.cli.errors import CliError
    path = getattr(args, 'plant_frf', None)
    if path is None:
        if getattr(args, 'min_coherence', None) is not None:
            raise CliError('--min-coherence does not apply without --plant-frf (it is the '
                           'coherence the measured FRF is checked against)')
        return None
    from cglp_core.model.frf_data import FRFData
    if args.min_coherence is None:
        args.min_coherence = DEFAULT_MIN_COHERENCE
    try:
        frf = FRFData.from_csv(path)
        # tune has no --wc-hz: it designs at the reference crossover, the parameter's default
        wc_hz = getattr(args, 'wc_hz', None) or _CONTROLLER['wc_hz'].default
        frf.check_points_below(2.0 * math.pi * wc_hz)
    except ValueError as exc:
        msg = str(exc)
        raise CliError(msg if msg.startswith(f'{path}:') else f'{path}: {msg}') from None
    return frf


def plant_frf_report(args: argparse.Namespace, plant, designs) -> dict | None:
    """
    Extrapolation note and coherence warnings for designs made on ``--plant-frf`` data.

    Prints each warning to stderr (``cglp <command>: warning: ...``) and
    returns ``{'frf': file, 'extrapolated': bool, 'note': str|None,
    'warnings': [...]}`` for the JSON output; None without ``--plant-frf``.
    """
    if plant is None:
        return None
    import sys

    from cglp_core.design import W_HIGH
    points = {'w_high (G_pre)': W_HIGH}
    for d in designs:
        points.setdefault(f'wc ({d.element} gamma {d.gamma:g})', d.wc)
    # one entry per distinct frequency keeps the messages short for a sweep
    seen, unique = set(), {}
    for label, w in points.items():
        key = round(float(w), 6)
        if key not in seen:
            seen.add(key)
            unique[label] = w
    note = plant.extrapolation_note(unique)
    warnings = plant.coherence_warnings(unique, args.min_coherence)
    for w in warnings:
        print(f'cglp {args.command}: warning: {args.plant_frf}: {w}', file=sys.stderr)
    return {'frf': args.plant_frf, 'extrapolated': note is not None, 'note': note,
            'warnings': warnings}


# (key, width, format): the table of `cglp design` and of the experiment report.
COLUMNS = (('element', 11, '<'), ('gamma', 5, '>.2f'), ('alpha', 7, '>.4f'),
           ('phase_lead_deg', 14, '>.2f'), ('scale_a', 7, '>.3f'), ('kp', 11, '>.4g'),
           ('wc_hz', 8, '>.2f'), ('pm_deg', 7, '>.2f'), ('g_pre_db', 9, '>.2f'))


def format_table(designs) -> str:
    """Fixed-width table of design dicts (as printed by ``cglp design``)."""
    lines = [' '.join(f'{name:{fmt[0]}{width}}' for name, width, fmt in COLUMNS)]
    for d in designs:
        lines.append(' '.join(f'{d[name]:{fmt[0]}{width}{fmt[1:]}}'
                              for name, width, fmt in COLUMNS))
    return '\n'.join(lines)
