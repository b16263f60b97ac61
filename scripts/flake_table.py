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

"""Tabulate the failures of the JUnit XML files of a flake hunt, by test (a markdown table)."""
from __future__ import annotations

from collections import Counter
from pathlib import Path
import re
import sys
import xml.etree.ElementTree as ET


def tabulate(directory: Path) -> str:
    """Return the markdown table of failures per test over every ``run*.xml`` in ``directory``."""
    files = sorted(directory.glob('run*.xml'))
    runs = {re.match(r'run(\d+)', f.name).group(1) for f in files}
    failures: Counter[str] = Counter()
    totals = Counter()
    for path in files:
        for case in ET.parse(path).getroot().iter('testcase'):
            name = f'{case.get("classname", "")}::{case.get("name", "")}'
            totals['tests'] += 1
            if case.find('failure') is not None or case.find('error') is not None:
                failures[name] += 1
                totals['failed'] += 1
            elif case.find('skipped') is not None:
                totals['skipped'] += 1
    lines = [f'{len(runs)} runs, {totals["tests"]} test executions, '
             f'{totals["failed"]} failed, {totals["skipped"]} skipped', '',
             '| test | failures |', '|---|---|']
    lines += [f'| {name} | {count} of {len(runs)} |' for name, count in failures.most_common()]
    if not failures:
        lines.append('| (none) | 0 |')
    return '\n'.join(lines)


if __name__ == '__main__':
    print(tabulate(Path(sys.argv[1] if len(sys.argv) > 1 else '.')))
