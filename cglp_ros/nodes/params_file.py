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
Check the ``--params-file`` files of a node's command line before rcl reads them.

rcl parses every ``--ros-args --params-file FILE`` at ``rclpy.init`` and
fails with a log line and a multi-line error; a value of the wrong type
fails later, at ``declare_parameter``, without naming the file; an unknown
name is silently ignored.  :func:`check_params_files` reads each file with
PyYAML first, as rcl will, and

* raises :class:`ParamsFileError` (one line naming the file and the key) for
  malformed YAML, a structure other than
  ``NODE: {ros__parameters: {NAME: VALUE, ...}}`` (``NODE`` a node name, a
  full name ``/ns/name``, or a pattern with ``*`` (one name) and ``**`` (any
  number of names), e.g. ``/**`` or ``/**/controller``; nested mappings of
  namespaces are joined with ``/`` as rcl does), and for a value of this
  node's entry that has the wrong type or is outside the parameter's range;
* returns a warning naming the parameters of this node's entries that are in
  no schema (they are ignored, as rclpy ignores them).

Entries for other nodes are checked for structure only.  A name in an entry
that matches several nodes (a pattern) is unknown only when neither this
node nor a node of :data:`cglp_ros.params.TABLES` has it: ``/**`` is meant
to be shared.
"""
from __future__ import annotations

import re
import sys

from cglp_core.errors import ParameterError

__all__ = ['ParamsFileError', 'params_files', 'node_fqn', 'key_matches', 'check_params_files',
           'check_nodes_params_files',
           'shared_names']

#: Parameters every rclpy node accepts besides its own.
ROS_BUILTIN = ('use_sim_time', 'start_type_description_service')
_BUILTIN_PREFIXES = ('qos_overrides.',)
#: ``--ros-args`` options that take a value (the value is skipped when scanning).
_WITH_VALUE = ('-p', '--param', '-e', '--enclave', '--log-level', '--log-config-file',
               '--log-file-name')
_TOKEN = re.compile(r'[A-Za-z0-9_]+|\*|\*\*')


class ParamsFileError(ParameterError):
    """A params file rcl cannot read or whose value this node cannot take; names file and key."""


def _loader():
    import yaml

    class Loader(yaml.SafeLoader):
        """PyYAML's safe loader with rcl's floats: ``1e-3`` is a number (YAML 1.1 needs a dot)."""

    Loader.add_implicit_resolver(
        'tag:yaml.org,2002:float',
        re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$""", re.X),
        list('-+0123456789.'))
    return Loader


def _ros_sections(argv):
    """Yield the words inside ``--ros-args ... [--]`` sections."""
    inside = False
    for arg in argv:
        if arg == '--ros-args':
            inside = True
        elif inside and arg == '--':
            inside = False
        elif inside:
            yield arg


def _options(argv):
    """Yield ``(option, value)`` of the ``--ros-args`` sections."""
    words = iter(_ros_sections(argv))
    for word in words:
        if word in ('--params-file', '-r', '--remap') + _WITH_VALUE:
            yield word, next(words, None)


def params_files(argv) -> list[str]:
    """Return the files of every ``--params-file FILE`` in ``argv``'s ROS sections, in order."""
    return [value for option, value in _options(argv) if option == '--params-file'
            and value is not None]


def node_fqn(argv, name: str, namespace: str = '/') -> str:
    """
    Return the node's full name after the ``-r __node:=`` / ``-r __ns:=`` remaps in ``argv``.

    A rule prefixed ``NODE:`` applies only to the node called ``NODE``.
    """
    for option, rule in _options(argv):
        if option not in ('-r', '--remap') or rule is None or ':=' not in rule:
            continue
        lhs, rhs = rule.split(':=', 1)
        target, _, what = lhs.rpartition(':')
        if target and target != name:
            continue
        if what == '__node':
            name = rhs
        elif what == '__ns':
            namespace = rhs if rhs.startswith('/') else '/' + rhs
    return namespace.rstrip('/') + '/' + name


def key_matches(key: str, fqn: str) -> bool:
    """
    Tell if the params-file node key ``key`` applies to the node ``fqn``, as rcl matches it.

    ``*`` stands for one name, ``**`` for any number (also none); a key without
    a leading ``/`` is a full name from the root (``controller`` = ``/controller``).
    """
    tokens = key.strip('/').split('/')
    pattern = ''.join('(?:/[^/]+)*' if t == '**' else '/[^/]+' if t == '*'
                      else '/' + re.escape(t) for t in tokens)
    return re.fullmatch(pattern, fqn) is not None


def _type_problem(p, value) -> str | None:
    """Say why rclpy would refuse the type of ``value`` where ``value_problem`` would not."""
    if p.kind == 'double' and isinstance(value, int) and not isinstance(value, bool) \
            and not p.int_ok:
        return (f'{value} is an integer and {p.name} a double: write {value}.0 (ROS '
                'parameters are strictly typed)')
    if p.kind == 'string_array' and not isinstance(value, list):
        return f'{value!r} is not a list of strings'
    return None


def _value_shape(where: str, name: str, value) -> None:
    """Refuse values rcl cannot read: none, nested or mixed lists, mappings in lists."""
    scalar = (bool, int, float, str)
    if value is None:
        raise ParamsFileError(f'{where}: {name}: no value')
    if isinstance(value, list):
        if not value:
            raise ParamsFileError(f'{where}: {name}: an empty list has no type')
        if not all(isinstance(v, scalar) for v in value):
            raise ParamsFileError(f'{where}: {name}: a list must hold plain values')
        kinds = {bool if isinstance(v, bool) else type(v) for v in value}
        if len(kinds) > 1:
            raise ParamsFileError(f'{where}: {name}: the values of a list must all have one '
                                  'type')
    elif not isinstance(value, scalar):
        raise ParamsFileError(f'{where}: {name}: {value!r} is not a parameter value')


def _flatten(where: str, params: dict, prefix: str = '') -> dict:
    """``ros__parameters`` as rcl reads them: nested mappings become dotted names."""
    out = {}
    for name, value in params.items():
        if isinstance(name, (bool, int, float)):
            name = str(name)             # rcl reads every key as text
        if not isinstance(name, str) or not name:
            raise ParamsFileError(f'{where}: parameter name {name!r} is not a name')
        full = prefix + name
        if isinstance(value, dict):
            out.update(_flatten(where, value, full + '.'))
        else:
            _value_shape(where, full, value)
            out[full] = value
    return out


def _entries(path: str, tree, namespace: str = '') -> list[tuple[str, dict]]:
    """Return ``[(node key, {name: value})]``; raise on a structure rcl refuses."""
    out = []
    if not isinstance(tree, dict):
        raise ParamsFileError(f'params file {path}: {namespace or "top level"}: expected a '
                              'mapping NODE: {ros__parameters: {NAME: VALUE}}, got '
                              f'{type(tree).__name__}')
    for key, value in tree.items():
        if key == 'ros__parameters':
            if not namespace:
                raise ParamsFileError(f'params file {path}: ros__parameters must be under a '
                                      'node name (e.g. controller: or /**:)')
            where = f'params file {path}: {namespace}'
            if not isinstance(value, dict):
                raise ParamsFileError(f'{where}: ros__parameters must be a mapping '
                                      'NAME: VALUE')
            out.append((namespace, _flatten(where, value)))
            continue
        if not isinstance(key, str) or not key:
            raise ParamsFileError(f'params file {path}: {namespace or "top level"}: key '
                                  f'{key!r} is not a node name')
        tokens = key.strip('/').split('/')
        bad = [t for t in tokens if not _TOKEN.fullmatch(t)]
        if bad:
            raise ParamsFileError(f'params file {path}: node key {key!r}: {bad[0]!r} is not a '
                                  "name (letters, digits, '_'), '*' or '**'")
        full = (namespace.rstrip('/') + '/' + key.strip('/')) if namespace else key
        if value is None:
            raise ParamsFileError(f'params file {path}: {full}: nothing under it (expected '
                                  'ros__parameters: {NAME: VALUE})')
        if not isinstance(value, dict):
            raise ParamsFileError(f'params file {path}: {namespace or "top level"}: {key}: '
                                  f'{value!r} is not under ros__parameters (expected '
                                  'NODE: {ros__parameters: {NAME: VALUE}})')
        out += _entries(path, value, full)
    return out


def shared_names() -> set[str]:
    """Return the parameter names of the cglp nodes in :data:`cglp_ros.params.TABLES`."""
    from cglp_ros import params as P
    return {p.name for table in P.TABLES.values() for p in table}


def _builtin(name: str) -> bool:
    return name in ROS_BUILTIN or name.startswith(_BUILTIN_PREFIXES)


def check_params_files(argv, name: str, table, shared_names=()) -> list[str]:
    """
    Check every ``--params-file`` of ``argv`` for the node ``name`` (see the module notes).

    Parameters
    ----------
    argv : list of str
        The process's command line (with ``--ros-args`` sections).
    name : str
        The node's name before remapping.
    table : tuple of Param
        The node's parameter schema.
    shared_names : iterable of str
        Names other cglp nodes have: in an entry with a pattern key they are not unknown.

    Returns
    -------
    list of str
        One warning per file that gives this node unknown parameters.

    Raises
    ------
    ParamsFileError
        A file rcl cannot read, or a value of this node that it cannot take; the
        message names the file and the key.

    """
    from cglp_ros import params as P
    import yaml

    fqn = node_fqn(argv, name)
    schema = P.by_name(table)
    shared = set(schema) | set(shared_names)
    warnings = []
    for path in params_files(argv):
        try:
            with open(path, encoding='utf-8') as f:
                text = f.read()
        except (OSError, UnicodeDecodeError) as exc:
            raise ParamsFileError(f'params file {path}: cannot read it: '
                                  f'{getattr(exc, "strerror", None) or exc}') from None
        try:
            tree = yaml.load(text, Loader=_loader())  # noqa: S506 - a SafeLoader subclass
            alias = next((t for t in yaml.scan(text) if isinstance(t, yaml.AliasToken)), None)
            if alias is not None:
                raise ParamsFileError(f'params file {path}: line {alias.start_mark.line + 1}: '
                                      f'alias *{alias.value}: rcl does not support aliases')
        except yaml.YAMLError as exc:
            mark = getattr(exc, 'problem_mark', None)
            at = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
            problem = getattr(exc, 'problem', None) or str(exc)
            raise ParamsFileError(f'params file {path}: malformed YAML{at}: {problem}') \
                from None
        unknown = []
        for key, values in _entries(path, {} if tree is None else tree):
            if not key_matches(key, fqn):
                continue
            pattern = '*' in key
            for pname, value in values.items():
                p = schema.get(pname)
                if p is None:
                    if not _builtin(pname) and not (pattern and pname in shared) \
                            and pname not in unknown:
                        unknown.append(pname)
                    continue
                problem = _type_problem(p, value) or P.value_problem(p, value)
                if problem:
                    raise ParamsFileError(f'params file {path}: {key}: {pname}: {problem}')
        if unknown:
            warnings.append(f'params file {path}: ignoring parameter(s) {", ".join(unknown)}: '
                            f'not parameters of {fqn}')
    return warnings


def check_nodes_params_files(argv, prog: str, nodes) -> None:
    """
    Check the params files of ``argv`` for every ``(node name, table)`` of ``nodes``.

    What a process runs before rcl reads the files: unknown names are one
    ``prog: warning: ...`` line each on stderr, and a file rcl cannot read
    raises :class:`ParamsFileError` (the caller prints it as one line).
    """
    shared = shared_names()
    for name, table in nodes:
        for warning in check_params_files(argv, name, table, shared):
            print(f'{prog}: warning: {warning}', file=sys.stderr)
