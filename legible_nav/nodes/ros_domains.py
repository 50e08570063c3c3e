"""
A pool of ROS domain ids, each reserved by an exclusive lock on its own file.

The ROS tests (test/conftest.py) and the node benchmark (``bench_node``) both take their
``ROS_DOMAIN_ID`` from here, so no two of them running at the same time on this machine (other
checkouts, CI jobs) share a domain. The lock is held as long as its file descriptor is open
and goes with the process, however it ends. No rclpy here: the tests import this where rclpy
may be absent.
"""

from __future__ import annotations

import fcntl
from itertools import count
import os
from pathlib import Path
import tempfile


# Domain ids whose DDS ports stay clear of Linux's ephemeral range (32768-60999) with the
# default port scheme (port = 7400 + 250 * domain + offsets): 0-101 and 215-232. Domain 0 and
# the lowest ids are what people's own ROS systems use, so the pool is 20-101 and 215-232.
DOMAIN_POOL = tuple(range(20, 102)) + tuple(range(215, 233))
LOCK_DIR = Path(tempfile.gettempdir()) / 'legible_nav_ros_domains'
# Successive reservations of one process start at different ids of the pool.
_reservations = count()


def reserve_domain() -> tuple[int, int]:
    """
    Lock a free domain id of the pool; return (domain id, lock file descriptor).

    Close the descriptor to release the id. Raises RuntimeError when every id is locked.
    """
    LOCK_DIR.mkdir(exist_ok=True)
    start = (os.getpid() * 7919 + next(_reservations)) % len(DOMAIN_POOL)
    for k in range(len(DOMAIN_POOL)):
        domain = DOMAIN_POOL[(start + k) % len(DOMAIN_POOL)]
        fd = os.open(LOCK_DIR / f'{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        return domain, fd
    raise RuntimeError(f'all {len(DOMAIN_POOL)} ROS domain ids of the pool are in use '
                       f'(lock files in {LOCK_DIR})')
