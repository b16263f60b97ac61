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
Find a cglp topic in a bag when its nodes ran under a namespace.

The nodes publish relative names (``cglp/error``); a recorder under ``/axis1``
writes them fully qualified (``/axis1/cglp/error``).  :func:`resolve_topic`
turns the relative default into the bag's name: the topic itself when the bag
has it, else the one topic that ends in ``/cglp/error``.  More than one
namespace is an error naming them and the flag that chooses.

>>> resolve_topic({'/axis1/cglp/error': 5, '/diagnostics': 2}, 'cglp/error')
'/axis1/cglp/error'
>>> resolve_topic({'/cglp/error': 5}, 'cglp/error')
'/cglp/error'
>>> resolve_topic({'/a/cglp/error': 1, '/b/cglp/error': 1}, 'cglp/error')
Traceback (most recent call last):
...
cglp_ros.bag.errors.BagError: cglp/error is in 2 namespaces of the bag: /a/cglp/error, \
/b/cglp/error; choose one with --error-topic
"""
from __future__ import annotations

from cglp_ros.bag.errors import BagError

__all__ = ['resolve_topic', 'resolve_topics', 'namespace_of', 'in_namespace']


def resolve_topic(available, topic: str | None, flag: str = '--error-topic') -> str | None:
    """
    Return the bag's name for ``topic``.

    Parameters
    ----------
    available : iterable of str
        The bag's topics (a dict's keys will do).
    topic : str or None
        A fully qualified name (returned unchanged: the caller chose it) or a
        relative one (``cglp/error``), matched by suffix.  None stays None.
    flag : str
        The option that chooses the topic, named in the error.

    Returns
    -------
    str or None
        ``topic`` itself if the bag has it; else the one topic ``/.../topic``;
        else ``topic`` (the caller reports it missing).

    Raises
    ------
    BagError
        ``topic`` is relative and more than one namespace of the bag has it.

    """
    if not topic:
        return topic
    names = set(available)
    if topic in names or topic.startswith('/'):
        return topic
    matches = sorted(n for n in names if n == '/' + topic or n.endswith('/' + topic))
    if len(matches) > 1:
        raise BagError(f'{topic} is in {len(matches)} namespaces of the bag: '
                       f'{", ".join(matches)}; choose one with {flag}')
    return matches[0] if matches else topic


def resolve_topics(available, chosen: dict, defaults: dict) -> tuple[dict, str | None]:
    """
    Resolve several topics of one analysis together, in one namespace.

    Parameters
    ----------
    available : iterable of str
        The bag's topics.
    chosen : dict
        Flag -> the topic given (relative, absolute, or None/'' for none).
    defaults : dict
        Flag -> its relative default (``cglp/error``): an absolute chosen
        topic ending in it (``/axis2/cglp/error``) names the namespace the
        relative ones are looked for in first.

    Returns
    -------
    (dict, str or None)
        Flag -> the bag's name (:func:`resolve_topic`), and the namespace of
        the relative topics found ('' for the root; None: none or several).

    Raises
    ------
    BagError
        A relative topic in more than one namespace, none of them chosen.

    Examples
    --------
    >>> bag = ['/a/cglp/error', '/b/cglp/error', '/a/cglp/ref', '/b/cglp/ref']
    >>> resolve_topics(bag, {'--e': '/b/cglp/error', '--r': 'cglp/ref'},
    ...                {'--e': 'cglp/error', '--r': 'cglp/ref'})
    ({'--e': '/b/cglp/error', '--r': '/b/cglp/ref'}, '/b')

    """
    names = set(available)
    # only a relative default can name a namespace (/diagnostics is everyone's)
    given = {namespace_of(t, defaults[f]) for f, t in chosen.items()
             if t and t.startswith('/') and not defaults.get(f, '/').startswith('/')
             and t.endswith('/' + defaults[f])}
    preferred = given.pop() if len(given) == 1 else None
    out, spaces = {}, set()
    for flag, topic in chosen.items():
        if topic and not topic.startswith('/'):
            near = f'{preferred}/{topic}' if preferred is not None else None
            out[flag] = near if near in names else resolve_topic(names, topic, flag)
            if out[flag] in names:
                spaces.add(namespace_of(out[flag], topic))
        else:
            out[flag] = topic
    return out, (spaces.pop() if len(spaces) == 1 else preferred)


def namespace_of(resolved: str, topic: str) -> str:
    """
    Return the namespace a resolved topic lies in ('' for the root namespace).

    >>> namespace_of('/axis1/cglp/error', 'cglp/error'), namespace_of('/cglp/error', 'cglp/error')
    ('/axis1', '')
    """
    suffix = '/' + topic.lstrip('/')
    if resolved and resolved.endswith(suffix):
        return resolved[:-len(suffix)]
    return ''


def in_namespace(status_name: str, namespace: str | None) -> bool:
    """
    Check whether a diagnostic status comes from a node directly in ``namespace``.

    Status names are ``"<fully qualified node name>: <task>"``; one whose name
    does not start with ``/`` (another tool's, an older cglp's) is kept.
    ``namespace`` None keeps every status.

    >>> in_namespace('/axis1/controller: control loop', '/axis1')
    True
    >>> in_namespace('/axis2/controller: control loop', '/axis1')
    False
    >>> in_namespace('/controller: control loop', ''), in_namespace('cglp controller', '/a')
    (True, True)
    """
    if namespace is None or not status_name.startswith('/'):
        return True
    node = status_name.split(':', 1)[0].strip()
    return node.rpartition('/')[0] == namespace.rstrip('/')
