"""Errors of the ``cglp`` command line."""
from __future__ import annotations

from cglp_core.errors import CglpError

__all__ = ['CliError']


class CliError(CglpError):
    """A bad argument or file: reported as one line on stderr with exit status 2."""
