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
``cglp analyze BAG [BAG ...]``: tracking error, stamps, gaps and diagnostics of bags.

BAG is a rosbag2 bag directory (the recorder's: metadata.yaml + <name>_N.mcap),
an older recorder output directory with split_NNNN bags, or a bare .mcap/.db3
file.  The rt_controller's batched telemetry
(``cglp/rt/telemetry``) is unpacked into its samples; skipped deadlines,
missed deadlines, faults and gamma switches are reported.  The default topics
are relative: a bag recorded under a namespace (``/axis1/cglp/error``) is
found by suffix, and its ``/diagnostics`` are tallied for that namespace's
nodes only; a bag of several namespaces is a one-line error naming them and
``--error-topic``.  A topic given by flag that the bag does not have is an
error listing the bag's topics; ``--fs-hz`` that the stamps do not step at
is refused; a storage file of a bag of several files is analysed alone, with
a note.  Bad input (not a
bag, truncated, missing topic, empty, a malformed telemetry batch) is a
one-line error with exit status 2; ``--recover`` analyses what a truncated
bag still holds and skips malformed telemetry batches, noting each.
"""
from __future__ import annotations

import json
import math
import re

from cglp_core.errors import CglpError, ParameterError
from cglp_ros.wire import topics as T


def register(sub) -> None:
    p = sub.add_parser(
        'analyze', help='e_RMS, max|e|, gaps and diagnostics of recorded bags',
        description='Analyse the tracking error in rosbag2 bags: from the error topic, or '
                    'reference - position aligned by stamp.')
    p.add_argument('bags', nargs='+', metavar='BAG',
                   help='bag directory, older recorder directory with splits, or .mcap/.db3 file')
    p.add_argument('--error-topic', default=T.ERROR,
                   help=f'default {T.ERROR}: a relative name is found in the one namespace of '
                        'the bag that has it (/axis1/cglp/error); give the full name when the '
                        'bag holds several axes')
    p.add_argument('--telemetry-topic', default=T.RT_TELEMETRY,
                   help=f'batched rt_controller telemetry, default {T.RT_TELEMETRY}; "" to skip')
    p.add_argument('--reference-topic', default=T.REFERENCE, help=f'default {T.REFERENCE}')
    p.add_argument('--position-topic', default=T.ENCODER, help=f'default {T.ENCODER}')
    p.add_argument('--diagnostics-topic', default=None,
                   help=f'default {T.DIAGNOSTICS}; "" to skip; one given and not in the bag '
                        'is noted')
    p.add_argument('--field', default='position[0]',
                   help='message field holding the value (default position[0])')
    p.add_argument('--from', dest='source',
                   choices=('auto', 'error', 'telemetry', 'reference-position'), default='auto',
                   help='error topic, telemetry, r - y, or auto (the first of error topic, '
                        'telemetry present, else r - y)')
    p.add_argument('--fs-hz', type=float, metavar='HZ',
                   help='sample rate for gap counting (default: inferred from the stamps)')
    p.add_argument('--skip-s', type=float, default=0.0, metavar='S',
                   help='leave the first S seconds out of e_RMS and max|e| (default 0; '
                        'cglp simulate and cglp experiment use 0.1)')
    p.add_argument('--recover', action='store_true',
                   help='analyse what a truncated bag still holds instead of failing')
    p.add_argument('--engine', choices=('fast', 'rosbags'), default='fast',
                   help='reader: fast (own mcap scan, vectorised CDR) or rosbags Reader')
    p.add_argument('--json', action='store_true', help='print {"bags": [...]} as JSON')
    from cglp_ros.cli.common import add_plot_argument
    add_plot_argument(p, 'error vs time and its spectrum')
    p.set_defaults(func=run)


#: Stamps are whole nanoseconds: no sample rate above 1 GHz can be told apart.
MAX_FS_HZ = 1e9

#: analyze_bag's keywords -> the flags that set them (its errors name the keyword first).
_FLAG_OF = {'diagnostics_topic': '--diagnostics-topic', 'telemetry_topic': '--telemetry-topic',
            'error_topic': '--error-topic', 'reference_topic': '--reference-topic',
            'position_topic': '--position-topic', 'field': '--field', 'skip_s': '--skip-s',
            'fs': '--fs-hz', 'source': '--from', 'engine': '--engine'}


def _flag_error(exc: CglpError) -> CglpError:
    """Return the same error with the keyword that starts its message replaced by the flag."""
    msg = str(exc)
    name = re.match(r'[a-z_]+', msg)
    if name and name.group() in _FLAG_OF and msg[name.end():name.end() + 1] in (' ', ':'):
        return type(exc)(_FLAG_OF[name.group()] + msg[name.end():])
    return exc


def run(args) -> int:
    from cglp_ros.bag import analyze_bag, format_analysis, plot_analyses

    if args.fs_hz is not None and not (math.isfinite(args.fs_hz)
                                       and 0 < args.fs_hz <= MAX_FS_HZ):
        raise ParameterError(f'--fs-hz {args.fs_hz:g}: must be a sample rate in '
                             f'(0, {MAX_FS_HZ:g}] Hz (stamps are whole nanoseconds)')
    # a topic chosen by flag must be in the bag: a typo must not fall back to r - y
    defaults = {'error_topic': T.ERROR, 'reference_topic': T.REFERENCE,
                'position_topic': T.ENCODER, 'telemetry_topic': T.RT_TELEMETRY}
    required = [kw for kw, default in defaults.items()
                if getattr(args, kw) and getattr(args, kw) != default]
    given_diagnostics = args.diagnostics_topic is not None
    diagnostics_topic = args.diagnostics_topic if given_diagnostics else T.DIAGNOSTICS
    try:
        analyses = [
            analyze_bag(bag, error_topic=args.error_topic or None,
                        reference_topic=args.reference_topic or None,
                        position_topic=args.position_topic or None, fs=args.fs_hz,
                        diagnostics_topic=diagnostics_topic or None, field=args.field,
                        source=args.source, recover=args.recover, engine=args.engine,
                        skip_s=args.skip_s, telemetry_topic=args.telemetry_topic or None,
                        required=required)
            for bag in args.bags]
    except CglpError as exc:
        raise _flag_error(exc) from None
    if given_diagnostics and diagnostics_topic:
        for analysis in analyses:     # asked for by name: say so when it is not there
            if not analysis.diagnostics['messages']:
                analysis.notes.append(f'--diagnostics-topic {diagnostics_topic}: no messages '
                                      'in this bag')
    written = plot_analyses(analyses, args.plot) if args.plot else None
    if args.json:
        out = {'bags': [a.to_dict() for a in analyses]}
        if written:
            out['plot'] = str(written)
        print(json.dumps(out, indent=1, allow_nan=False))   # to_dict() writes null instead
    else:
        print('\n'.join(format_analysis(a) for a in analyses))
        if written:
            print(f'plot: {written}')
    return 0
