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

"""Run the Examples sections of the library's docstrings as doctests."""

import doctest
import importlib
import pkgutil

import cglp_core
import pytest

MODULES = ['cglp_core'] + sorted(
    m.name for m in pkgutil.walk_packages(cglp_core.__path__, 'cglp_core.'))


@pytest.mark.parametrize('name', MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f'{result.failed} of {result.attempted} examples failed in {name}'


def test_the_public_api_has_examples():
    assert doctest.testmod(cglp_core).attempted >= 2
