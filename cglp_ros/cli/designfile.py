"""``--design-file FILE``: take a design's numbers from a design file (``cglp tune`` writes one).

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
    """The Design of ``--design-file`` (None without it); design flags are refused beside it.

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
    return load_design_file(path, element=element)
