"""The error taxonomy of cglp: every error a user can cause is a :class:`CglpError`.

Each message names the parameter (or flag, file, row) and the allowed range,
and the operation that raised it changed no state.  The ``cglp`` command
reports a ``CglpError`` as one line with exit status 2; anything else is a bug
and shows its traceback (exit status 1).  The errors that stand for bad
values also derive from :class:`ValueError`, so ``except ValueError`` keeps
working.

Subpackages add their own (``cglp_ros.bag.errors``, ``cglp_ros.cli``).
"""
from __future__ import annotations

__all__ = ['CglpError', 'ParameterError', 'DesignError', 'StructureError', 'InputError']


class CglpError(Exception):
    """Base of every error a user of cglp can cause."""


class ParameterError(CglpError, ValueError):
    """A parameter or argument outside its allowed range or set of values."""


class DesignError(CglpError, ValueError):
    """The design procedure has no solution for the targets given (e.g. no crossover)."""


class StructureError(CglpError, ValueError):
    """Systems that do not fit together (shapes, orders, a controller of another structure)."""


class InputError(CglpError, ValueError):
    """Data that cannot be used: a malformed file, message or signal."""
