"""Fast DDS shared-memory segments that a killed participant leaves behind, found and removed (pure Python).

Every Fast DDS participant on the shared-memory transport (rmw_fastrtps adds it whenever discovery is
LOCALHOST) keeps in ``/dev/shm`` a segment ``fastrtps_<16 hex>`` with a lock file ``..._el`` that it holds
(flock) while it lives, and per listening port ``fastrtps_port<N>`` with ``..._el`` (or ``_sl``) and the
semaphore ``sem.fastrtps_port<N>_mutex``. A participant that exits removes its files; one killed with
SIGKILL (a supervised node the cell replaces, a cell killed by a test's timeout) leaves them: measured
here, 168 segments and 61 ports (92 MB of tmpfs, that is memory) after a day of fault tests. A segment
whose lock nobody holds belongs to no live process (the rule of Fast DDS's own ``fastdds shm clean``);
lock files younger than ``min_age_s`` are left alone, so a participant between creating its lock file
and locking it is never touched.
"""
from __future__ import annotations

import dataclasses
import fcntl
import os
import re
import time
from pathlib import Path

SHM_DIR = Path("/dev/shm")
#: A lock file younger than this is never taken for a zombie's [s] (creation and locking are microseconds apart).
MIN_AGE_S = 2.0
_SEGMENT_LOCK = re.compile(r"^fastrtps_[0-9a-z]{16}(_el|_sl)$")


@dataclasses.dataclass(frozen=True)
class ShmCleanup:
    """What :func:`remove_zombie_segments` found: zombie segments removed, and segments in use (left)."""

    segments_removed: int
    in_use: int

    def __str__(self) -> str:
        return f"{self.segments_removed} zombie Fast DDS segments removed from shared memory ({self.in_use} in use)"


def lock_held(path: Path) -> bool:
    """Whether a live process holds the lock on ``path`` (an exclusive non-blocking flock fails)."""
    try:
        with open(path, "ab") as f:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except OSError:
        return True


def remove_zombie_segments(directory: Path = SHM_DIR, min_age_s: float = MIN_AGE_S) -> ShmCleanup:
    """Remove the shared-memory segments (and their lock files) of Fast DDS participants that are gone.
    Ports are left alone: a port's number comes back with the next participant while live writers may
    still hold the old one (Fast DDS checks a port it reopens itself), and they are the small part
    (52 KB a port, 549 KB a segment here)."""
    try:
        names = os.listdir(directory)
    except OSError:
        return ShmCleanup(0, 0)
    now, removed, in_use = time.time(), 0, 0
    for name in names:
        if not _SEGMENT_LOCK.match(name):
            continue
        lock = directory / name
        try:
            if now - lock.stat().st_mtime < min_age_s or lock_held(lock):
                in_use += 1
                continue
        except OSError:                 # removed meanwhile (its owner exited)
            continue
        for p in (directory / name[:-3], lock):
            try:
                p.unlink()
            except OSError:
                pass
        removed += 1
    return ShmCleanup(removed, in_use)
