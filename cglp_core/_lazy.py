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
Lazy package exports: a name is imported when it is first used.

Why: ``import cglp_core.errors`` ran every subpackage's ``__init__``, which
imported python-control, scipy.signal (and through it scipy.stats) and
matplotlib: 4 s of CPU on the lab's 2-core PC before a node could answer
``--help``, reject a parameter, or start recording.  With lazy exports each
module imports only what it uses; ``cglp_core.X`` and ``from cglp_core import
X`` keep working (PEP 562).
"""
from __future__ import annotations

import importlib
import sys
import types


class _LazyPackage(types.ModuleType):
    """A package whose exported names are imported on first use."""

    def __getattr__(self, name: str):
        lazy = self.__dict__['_lazy_where']
        sub = lazy.get(name)
        if sub is None:
            if name in self.__dict__['_lazy_submodules']:
                return importlib.import_module(f'{self.__name__}.{name}')
            raise AttributeError(f'module {self.__name__!r} has no attribute {name!r}')
        value = getattr(importlib.import_module(f'{self.__name__}.{sub}'), name)
        self.__dict__[name] = value             # later lookups skip __getattr__
        return value

    def __setattr__(self, name: str, value) -> None:
        # Importing submodule ``discretize`` binds it on the package, over the
        # exported function ``discretize``; the eager imports this replaces
        # bound the function last, so the function keeps winning.
        if name in self.__dict__['_lazy_where'] and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)

    def __dir__(self):
        return sorted(set(self.__dict__) | set(self.__dict__['_lazy_where'])
                      | self.__dict__['_lazy_submodules'])


def lazy_exports(package: str, exports: dict[str, tuple[str, ...]], submodules=()) -> list:
    """
    Make ``package`` import its exported names on first use.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    exports : dict
        Submodule (relative to ``package``) to the names it exports.
    submodules : iterable of str
        Submodules reachable as attributes without an import of their own
        (``cglp_core.sim.simulate`` after ``import cglp_core``).

    Returns
    -------
    list of str
        The exported names, in order: the package's ``__all__``.

    """
    module = sys.modules[package]
    module.__dict__['_lazy_where'] = {name: sub for sub, names in exports.items()
                                      for name in names}
    module.__dict__['_lazy_submodules'] = frozenset(submodules)
    module.__class__ = _LazyPackage
    return list(module.__dict__['_lazy_where'])
