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
``--design-file FILE``: take a design's numbers from a design file (``cglp tune`` writes one).

Shared by ``cglp design``, ``cglp simulate`` and ``cglp experiment``; the
format is :mod:`cglp_core.design_file`.  (A module of its own, not a
subcommand: :data:`cglp_ros.cli.SUBCOMMANDS` does not list it.)
"""
from __future__ import annotations


def add_design_file_argument(parser) -> None:
    parser.add_argument('--design-file', metavar='FILE', default=None,
                        help='use the design numbers of this design file (cglp tune '
                             'writes OUT/best_design.json) instead of designing from the '
                             'flags; ELEMENT, if given, must be its element')


def design_from_file_args(args, element: str | None = None):
    """
    Load the Design of ``--design-file`` (None without it); design flags are refused beside it.

    Raises
    ------
    cglp_ros.cli.errors.CliError
        ``--gamma`` given as well (the file fixes it).
    cglp_core.errors.InputError
        The file is refused (another element, unknown schema version, ...).

    """
    path = getattr(args, 'design_file', None)
    if path is None:
        return None
    from cglp_core.design_file import load_design_file
    from cglp_ros.cli.errors import CliError
    if getattr(args, 'gamma', None) is not None:
        raise CliError('--gamma: the design file fixes gamma; give either --gamma or '
                       '--design-file')
    from cglp_ros import params as P
    from cglp_ros.cli.common import DESIGN_FLAG_NAMES
    given = sorted(P.given_flags(args) & set(DESIGN_FLAG_NAMES))
    if given:
        raise CliError(f'{given[0]} does not apply with --design-file (the file fixes the '
                       f'design); give either design flags or --design-file')
    return load_design_file(path, element=element)
