"""The README's library example runs as written."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_readme_library_example_runs(capsys):
    text = (ROOT / 'README.md').read_text()
    blocks = re.findall(r'```python\n(.*?)```', text, flags=re.S)
    assert blocks, 'README has no python example'
    exec(compile(blocks[0], 'README.md', 'exec'), {'__name__': 'readme'})
    out = capsys.readouterr().out
    assert "'element': 'cglp-gfore'" in out
