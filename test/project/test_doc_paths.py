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

"""Every repository path the README and doc/ name exists, and every link between them resolves."""
from __future__ import annotations

from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / 'README.md', *sorted((ROOT / 'doc').glob('*.md'))]
#: The repository's own top-level entries: a quoted path starting with one is ours.
TOP = ('cglp_core', 'stage_sim', 'cglp_ros', 'test', 'scripts', 'doc', 'config', 'launch',
       'locks', 'resource', '.ci', 'setup.py', 'setup.cfg', 'package.xml', 'README.md')
_QUOTED = re.compile(r'`([A-Za-z0-9_.][A-Za-z0-9_./-]*)`')
_LINK = re.compile(r'\]\(([^)\s]+)\)')


def _named_paths(text: str) -> set[str]:
    out = set()
    for token in _QUOTED.findall(text):
        path = token.split('::')[0].rstrip('/.')
        if path.split('/')[0] in TOP and ('/' in path or path in TOP):
            out.add(path)
    return out


@pytest.mark.parametrize('doc', DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_path_a_doc_names_exists(doc):
    missing = sorted(p for p in _named_paths(doc.read_text()) if not (ROOT / p).exists())
    assert not missing, f'{doc.relative_to(ROOT)} names paths that do not exist: {missing}'


@pytest.mark.parametrize('doc', DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_link_resolves(doc):
    text = doc.read_text()
    broken = []
    for target in _LINK.findall(text):
        if re.match(r'[a-z]+://', target):
            continue
        path, _, anchor = target.partition('#')
        where = (doc.parent / path) if path else doc
        if not where.exists():
            broken.append(target)
        elif anchor and where.suffix == '.md' and anchor not in _anchors(where.read_text()):
            broken.append(target)
    assert not broken, f'{doc.relative_to(ROOT)} links to what is not there: {broken}'


def _anchors(text: str) -> set[str]:
    """Return the anchors GitHub gives a Markdown file's headings."""
    out = set()
    for heading in re.findall(r'^#+ (.+)$', text, flags=re.M):
        slug = re.sub(r'[^\w\- ]', '', heading.strip().lower()).replace(' ', '-')
        out.add(slug)
    return out


def test_the_readme_stays_short():
    # the reference material lives in doc/; the README is what it is, the two
    # commands, a quick tour and the links
    assert len((ROOT / 'README.md').read_text().splitlines()) <= 250
