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
The layout of a bag directory: its metadata.yaml and its storage files.

Shared by the reader (:mod:`cglp_ros.bag.reader`) and the reindexer
(:mod:`cglp_ros.bag.reindex`): :func:`load_metadata` reads and checks a
metadata.yaml, :func:`storage_files` lists the ``.mcap`` / ``.db3`` files in
natural order, :func:`numbered` / :func:`numbering_gaps` follow rosbag2's
``<name>_0``, ``<name>_1``, ... naming of a split bag's files, and
:data:`INTERRUPTED_MARKER` marks the directory of a run cut short (a
well-formed bag that nothing else tells apart from a whole one).
"""
from __future__ import annotations

from pathlib import Path
import re

from cglp_ros.bag.errors import NotABagError, one_line

__all__ = ['INTERRUPTED_MARKER', 'mark_interrupted', 'interrupted_note', 'checked_metadata',
           'load_metadata', 'natural_key', 'numbered', 'numbering_gaps', 'storage_files']


def natural_key(p: Path):
    """Sort key: numbers in a name compare as numbers (``x_2`` before ``x_10``)."""
    return [int(t) if t.isdigit() else t for t in re.split(r'(\d+)', p.name)]


def load_metadata(path: Path) -> dict:
    """Load the ``rosbag2_bagfile_information`` of a metadata.yaml, checked enough to read."""
    from ruamel.yaml import YAML
    try:
        data = YAML(typ='safe').load(path.read_text())
        info = data['rosbag2_bagfile_information']
        _ = info['storage_identifier']
    except Exception as exc:  # noqa: BLE001 - yaml errors, KeyError, TypeError, OSError
        raise NotABagError(f'{path}: unreadable rosbag2 metadata ({one_line(exc)})') from None
    return checked_metadata(info, path)


def checked_metadata(info: dict, path) -> dict:
    """Add ``_topics`` (name -> (type, count)) to a metadata dict, checking its topic entries."""
    topics = {}
    for i, t in enumerate(info.get('topics_with_message_count') or []):
        try:
            tm = t['topic_metadata']
            name, msgtype, count = str(tm['name']), str(tm['type']), t.get('message_count', 0)
            if isinstance(count, bool) or not isinstance(count, int) or count < 0:
                raise ValueError(f'message_count {count!r} is not a count')
        except (KeyError, TypeError, ValueError) as exc:
            raise NotABagError(f'{path}: unreadable rosbag2 metadata (topics_with_message_count '
                               f'entry {i}: {one_line(exc)})') from None
        topics[name] = (msgtype, topics.get(name, ('', 0))[1] + count)
    info['_topics'] = topics
    return info


_NUMBERED_RE = re.compile(r'^(.*)_(\d+)\.(mcap|db3)$')


def numbered(directory: Path, files) -> dict[int, Path]:
    """
    Return index -> file for the files named ``<stem>_<i>.<ext>`` (rosbag2's split naming).

    ``<stem>`` is the bag directory's name when it was recorded; the directory
    may have been renamed since, so the stem most of the files share is taken
    (the directory's name breaks a tie).
    """
    groups: dict[str, dict[int, Path]] = {}
    for p in files:
        m = _NUMBERED_RE.match(p.name)
        if m and Path(p.name).stem != directory.name:    # <bag>/<bag>.mcap: one file, rosbags
            groups.setdefault(m.group(1), {})[int(m.group(2))] = p
    if not groups:
        return {}
    stem = max(groups, key=lambda g: (len(groups[g]), g == directory.name))
    return groups[stem]


def numbering_gaps(directory: Path, files) -> list[str]:
    """
    Name the files missing from the numbering ``<name>_0``, ``<name>_1``, ... as notes.

    rosbag2 and the recorder number the storage files of a bag without holes
    from 0, so a hole is a lost file (files lost at the end leave no hole).
    """
    have = numbered(directory, files)
    if not have:
        return []
    missing = [i for i in range(max(have) + 1) if i not in have]
    if not missing:
        return []
    ext = next(iter(have.values())).suffix
    stem = _NUMBERED_RE.match(next(iter(have.values())).name).group(1)
    names = ', '.join(f'{stem}_{i}{ext}' for i in missing[:5])
    return [f'{directory}: {len(missing)} storage file(s) missing ({names}'
            f'{" ..." if len(missing) > 5 else ""}; they are numbered from 0 without holes)']


def storage_files(d: Path) -> list[Path]:
    """List the ``.mcap`` / ``.db3`` files of a directory in natural order (``x_2`` < ``x_10``)."""
    return sorted([p for p in d.iterdir() if p.is_file() and p.suffix in ('.mcap', '.db3')],
                  key=natural_key)


#: A file in the bag directory of a run that was cut short; ``cglp analyze`` reports it.
INTERRUPTED_MARKER = 'cglp_interrupted.txt'


def mark_interrupted(bag: Path, why: str) -> None:
    """
    Mark the bag directory of a run that was cut short (the recorder closed it cleanly).

    A cut bag is well formed: nothing in it tells that the run stopped early,
    so :func:`interrupted_note` finds this file instead.
    """
    bag = Path(bag)
    if bag.is_dir():
        (bag / INTERRUPTED_MARKER).write_text(why + '\n')


def interrupted_note(path) -> str | None:
    """
    Say why the bag at ``path`` is partial if :func:`mark_interrupted` marked it, else None.

    ``path`` is the run's bag directory, one of its splits, or a file in a split.
    """
    path = Path(path)
    for d in (path, path.parent, path.parent.parent)[:3 if path.is_file() else 2]:
        marker = d / INTERRUPTED_MARKER
        if marker.is_file():
            try:
                why = ' '.join(marker.read_text(errors='replace').split())[:300]
            except OSError:
                why = ''
            return f'{d}: the run was interrupted ({why or "no reason given"}); the bag is partial'
    return None
