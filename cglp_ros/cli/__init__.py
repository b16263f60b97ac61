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
The ``cglp`` command-line tool.

Each subcommand lives in its own module ``cglp_ros.cli.<name>`` exposing
``register(subparsers)``; that keeps this file free of merge conflicts and the
start-up light (heavy imports happen inside each command).
"""
from __future__ import annotations

import argparse
import importlib
import sys

from cglp_core.errors import CglpError
from cglp_ros.cli.errors import CliError

__all__ = ['CliError', 'OneLineParser', 'StdoutWriteError', 'build_parser', 'main']

SUBCOMMANDS = ('df', 'design', 'stability', 'simulate', 'frf', 'trajectory',
               'experiment', 'analyze', 'bag', 'bench', 'identify', 'predict', 'tune',
               'study_reset', 'precompile')


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument as a single line (exit status 2)."""

    def error(self, message):
        self.exit(2, f'{self.prog}: error: {message}\n')


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog='cglp', description='CgLp reset control: design, analysis, simulation, experiments.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f'cglp_ros.cli.{name}')
        except ModuleNotFoundError as exc:
            if exc.name != f'cglp_ros.cli.{name}':
                raise
            continue
        module.register(sub)
    return parser


def sub_names(parser) -> list[str]:
    """Return the subcommands ``parser`` has."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return list(sub.choices)


class StdoutWriteError(Exception):
    """Standard output refused a write (a full disk, ``> /dev/full``, an I/O error)."""


class _GuardedStdout:
    """Standard output whose write errors (not a closed pipe) become :class:`StdoutWriteError`."""

    def __init__(self, stream):
        self._stream = stream

    def _guard(self, method, *args):
        try:
            return method(*args)
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise StdoutWriteError(exc.strerror or str(exc)) from None

    def write(self, text):
        return self._guard(self._stream.write, text)

    def flush(self):
        return self._guard(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _silence_stdout() -> None:
    """Point stdout at /dev/null: the interpreter's last flush must not fail again."""
    import os
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.__stdout__.fileno())
        os.close(null)
    except (OSError, AttributeError, ValueError):
        pass
    sys.stdout = open(os.devnull, 'w')      # noqa: SIM115 - lives until the process ends


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, 'func', None):
        parser.print_help()
        print(f'cglp: error: a COMMAND is required ({", ".join(sorted(sub_names(parser)))})',
              file=sys.stderr)
        return 2
    stdout = sys.stdout
    sys.stdout = _GuardedStdout(stdout)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()
        return code
    except CglpError as exc:
        # User errors name the parameter, flag or file and the allowed range; anything
        # else is a bug and keeps its traceback (exit status 1).
        print(f'cglp {args.command}: error: {" ".join(str(exc).split())}', file=sys.stderr)
        return 2
    except StdoutWriteError as exc:
        print(f'cglp {args.command}: error: cannot write to standard output: {exc}',
              file=sys.stderr)
        if stdout is sys.__stdout__:
            _silence_stdout()
            stdout = sys.stdout
        return 1
    except BrokenPipeError:
        return 0
    finally:
        if isinstance(sys.stdout, _GuardedStdout):
            sys.stdout = stdout
