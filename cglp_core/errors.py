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
The error taxonomy of cglp: every error a user can cause is a :class:`CglpError`.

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
