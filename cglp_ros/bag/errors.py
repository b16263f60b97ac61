"""The errors of bag I/O: every one is an :class:`~cglp_core.errors.InputError`.

Messages are one line and name the file (and the chunk, row or message where
known), so that ``cglp analyze`` can print them as they are.
"""
from __future__ import annotations

from cglp_core.errors import InputError

__all__ = ['BagError', 'NotABagError', 'TruncatedBagError', 'MissingTopicError',
           'EmptyBagError', 'one_line']


class BagError(InputError):
    """Unusable bag input; the message is one line and names the path."""


class NotABagError(BagError):
    """The path is not a rosbag2 bag (nor a recorder directory, mcap or db3 file)."""


class TruncatedBagError(BagError):
    """Part of the bag is missing, cut or damaged.

    Parameters
    ----------
    message : str
        What is missing, naming the file.
    readable : int, optional
        How many messages (all topics) could still be read.
    """

    def __init__(self, message: str, readable: int = 0):
        super().__init__(message)
        self.readable = readable


class MissingTopicError(BagError):
    """A topic the analysis needs is not in the bag (or has no messages)."""


class EmptyBagError(BagError):
    """The bag holds no messages at all."""


def one_line(text) -> str:
    """``text`` with every run of whitespace (newlines too) collapsed to one space.

    Third-party exceptions (yaml, sqlite3, rosbags) carry multi-line messages;
    the CLI promises one line per error.
    """
    return ' '.join(str(text).split())
