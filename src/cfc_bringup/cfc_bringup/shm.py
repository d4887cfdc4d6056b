"""
Fast DDS shared-memory files of our own processes, and their removal after a SIGKILL.

A participant that exits cleanly removes its ``/dev/shm/fastrtps_*`` segment; one killed
with SIGKILL leaves it behind (about 0.5 MB each). The orchestrator notes which files
each of its processes maps while it runs (`files_of`), and after the run removes those
of the processes that were killed, only when no living process still uses them
(`remove_unused`), so a file of another run is never touched.
"""

import os

SHM = '/dev/shm'
PREFIX = 'fastrtps_'


def files_of(pid):
    """Return the Fast DDS shared-memory files process ``pid`` maps or holds open."""
    found = set()
    try:
        with open(f'/proc/{pid}/maps') as handle:
            for line in handle:
                path = line.rsplit(None, 1)[-1]
                if path.startswith(f'{SHM}/{PREFIX}'):
                    found.add(path)
        for fd in os.listdir(f'/proc/{pid}/fd'):
            try:
                target = os.readlink(f'/proc/{pid}/fd/{fd}')
            except OSError:
                continue
            if target.startswith(f'{SHM}/{PREFIX}'):
                found.add(target)
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        pass
    # A segment's lock file goes with it.
    return found | {path + '_el' for path in found if not path.endswith('_el')
                    and os.path.exists(path + '_el')}


def _in_use():
    used = set()
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            used |= files_of(int(entry))
    return used


def remove_unused(paths):
    """Remove those of ``paths`` that no living process uses; return the removed ones."""
    if not paths:
        return []
    used = _in_use()
    removed = []
    for path in sorted(paths):
        if path in used or not os.path.exists(path):
            continue
        try:
            os.remove(path)
            removed.append(path)
        except OSError:
            pass
    return removed
