"""Test helper: which ROS domain a test runs in, so that parallel test runs never meet.

Not a test module (no ``test_`` prefix); ``conftest.py`` uses it.

* ``ROS_DOMAIN_ID`` set in the environment: every test uses it (the CI job or
  the developer chose it, e.g. one per parallel job).
* Not set: each test takes a *free* domain.  Free means that no other test
  process holds its lock file (``flock``, released by the kernel when the
  holder exits, even after SIGKILL) and that no DDS participant on this host
  has bound its discovery port (another ROS program that did not take a lock).

Domains 1..101 only: with Fast DDS's default port mapping (7400 + 250 d + ...)
higher domains reach Linux's ephemeral port range.
"""
from __future__ import annotations

import errno
import fcntl
import os
import socket
import tempfile
from pathlib import Path

DOMAINS = range(1, 102)
LOCK_DIR = Path(tempfile.gettempdir()) / 'cglp-ros-domains'


def discovery_port(domain: int) -> int:
    """The unicast discovery port of participant 0 in ``domain`` (RTPS default mapping)."""
    return 7400 + 250 * domain + 10


def port_in_use(port: int) -> bool:
    """A UDP socket on this host already has ``port`` (a DDS participant is in the domain)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind(('0.0.0.0', port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return True
            raise
    return False


class DomainLock:
    """An exclusive hold on one domain until :meth:`release` (or the process exits)."""

    def __init__(self, domain: int, fd: int | None):
        self.domain = domain
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)          # closing the descriptor drops the flock
            self._fd = None


def _try_lock(domain: int, lock_dir: Path) -> int | None:
    lock_dir.mkdir(parents=True, exist_ok=True)
    fd = os.open(lock_dir / f'{domain}.lock', os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def take_domain(environ=os.environ, lock_dir: Path = LOCK_DIR, start: int = 0) -> DomainLock:
    """The domain for one test: ``ROS_DOMAIN_ID`` if set, else a free one, held until released.

    ``start`` rotates where the search begins (so consecutive tests of one
    process do not reuse a domain whose participants may still be shutting
    down).

    Raises
    ------
    RuntimeError
        Every domain is taken.
    """
    chosen = environ.get('ROS_DOMAIN_ID', '').strip()
    if chosen:
        return DomainLock(int(chosen), None)
    order = list(DOMAINS)
    offset = start % len(order)
    for domain in order[offset:] + order[:offset]:
        fd = _try_lock(domain, lock_dir)
        if fd is None:
            continue
        if port_in_use(discovery_port(domain)):
            os.close(fd)
            continue
        return DomainLock(domain, fd)
    raise RuntimeError(f'no free ROS domain in {DOMAINS.start}..{DOMAINS.stop - 1}')
