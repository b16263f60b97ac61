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
The checks of the ament_python template's copyright test (ament_copyright is not on PyPI).

Every source file starts with a copyright line and the Apache-2.0 notice that
ament_copyright recognises, the license file is there, and setup.py and
package.xml name the same license.
"""

from pathlib import Path
import re
import xml.etree.ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parents[2]
NOTICE = ('Licensed under the Apache License, Version 2.0 (the "License");',
          'http://www.apache.org/licenses/LICENSE-2.0',
          'limitations under the License.')
COPYRIGHT = re.compile(r'^# Copyright (\d{4}(-\d{4})?) .+$', re.M)


def _sources():
    for folder in ('cglp_core', 'stage_sim', 'cglp_ros', 'test', 'launch', 'scripts', '.ci'):
        for path in sorted((ROOT / folder).rglob('*')):
            if path.suffix in ('.py', '.sh') or path.name == 'run':
                yield path
    yield ROOT / 'setup.py'


@pytest.mark.copyright
@pytest.mark.linter
def test_every_source_file_has_the_copyright_and_license_notice():
    missing = []
    for path in _sources():
        head = path.read_text().split('\n\n\n')[0][:2000]
        if not COPYRIGHT.search(head) or not all(n in head for n in NOTICE):
            missing.append(str(path.relative_to(ROOT)))
    assert not missing, f'no copyright/license notice in: {missing}'


@pytest.mark.copyright
@pytest.mark.linter
def test_license_file_and_metadata_agree():
    assert 'Apache License' in (ROOT / 'LICENSE').read_text()
    assert "license='Apache-2.0'" in (ROOT / 'setup.py').read_text()
    assert ET.parse(ROOT / 'package.xml').getroot().findtext('license') == 'Apache-2.0'
