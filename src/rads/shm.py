"""Stale Fast DDS shared-memory files: find and remove them (ROS-free, Linux /proc).

A process killed with SIGKILL leaves its Fast DDS segments, port files and
their lock and mutex files in /dev/shm.  ``fastdds shm clean`` removes only
some of them, and stale port files slow down discovery of later runs.  A
file group (``fastrtps_<name>``, ``fastrtps_<name>_el``,
``sem.fastrtps_<name>_mutex``) is stale when no live process maps or holds
open any of its files; only those are removed, never files another live
process uses.
"""

from __future__ import annotations

import os
from pathlib import Path

SHM = Path("/dev/shm")


def _group(name: str) -> str | None:
    if name.startswith("sem.fastrtps_") and name.endswith("_mutex"):
        return name[len("sem."):-len("_mutex")]
    if name.startswith("fastrtps_"):
        return name[:-len("_el")] if name.endswith("_el") else name
    return None


def _files_in_use(shm: Path) -> set[str]:
    used = set()
    prefix = str(shm) + "/"
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for line in (proc / "maps").read_text().splitlines():
                path = line.split(maxsplit=5)[-1] if line.count(" ") >= 5 else ""
                if path.startswith(prefix):
                    used.add(path[len(prefix):])
            for fd in (proc / "fd").iterdir():
                target = os.readlink(fd)
                if target.startswith(prefix):
                    used.add(target[len(prefix):])
        except OSError:
            continue  # the process ended meanwhile, or is not ours to read
    return used


def stale_fast_dds_files(shm: Path = SHM) -> list[Path]:
    if not shm.is_dir():
        return []
    used_groups = {_group(name) for name in _files_in_use(shm)} - {None}
    return sorted(path for path in shm.iterdir()
                  if (group := _group(path.name)) is not None and group not in used_groups)


def remove_stale_fast_dds_files(shm: Path = SHM) -> int:
    removed = 0
    for path in stale_fast_dds_files(shm):
        try:
            path.unlink()
            removed += 1
        except OSError:
            pass
    return removed
