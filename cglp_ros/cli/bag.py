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

"""``cglp bag``: bag maintenance; ``cglp bag reindex BAG`` rebuilds metadata.yaml."""
from __future__ import annotations

import json


def register(sub) -> None:
    p = sub.add_parser('bag', help='bag maintenance: reindex (rebuild metadata.yaml)')
    verbs = p.add_subparsers(dest='bag_command', metavar='VERB')
    r = verbs.add_parser(
        'reindex', help='rebuild BAG/metadata.yaml from the .mcap/.db3 files present, as '
                        'ros2 bag reindex (cut or damaged files are left out and reported)')
    r.add_argument('bag', metavar='BAG', help='the bag directory')
    r.add_argument('--dry-run', action='store_true',
                   help='report what would be written, change nothing')
    r.add_argument('--json', action='store_true', help='print the result as JSON')
    r.set_defaults(func=run_reindex)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def run_reindex(args) -> int:
    from cglp_ros.bag.reindex import reindex
    result = reindex(args.bag, write=not args.dry_run)
    if args.json:
        print(json.dumps({
            'path': str(result.path), 'written': result.written,
            'messages': result.message_count,
            'files': [{'path': f.path.name, 'messages': f.message_count} for f in result.files],
            'skipped': [{'path': f.path.name, 'reason': f.note} for f in result.skipped]}))
    else:
        print(result.summary())
    if not result.files:
        from cglp_ros.bag.errors import TruncatedBagError
        raise TruncatedBagError(f'{result.path}: no complete storage file to index; '
                                'metadata.yaml left as it was (cglp analyze --recover reads '
                                'what the files still hold)')
    return 0
