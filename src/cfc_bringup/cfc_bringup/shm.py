"""
Fast DDS shared-memory files of our own processes, and their removal after a SIGKILL.

What one Fast DDS participant (2.14, the wheels' version) keeps in ``/dev/shm``:

- its segment ``fastrtps_<16 hex>``, mapped, with the lock file ``fastrtps_<id>_el`` held
  open as long as the participant lives;
- two ports, ``fastrtps_port<N>``: the unicast port of its domain (7400 + 250 domain + 11
  + 2 participant) and one from a pool that starts at 7000 and is the same for every
  domain (the lowest free one). The owner maps its port and holds its
  ``fastrtps_port<N>_el`` open; every peer that sends to it maps it too.
- for each port a POSIX semaphore ``sem.fastrtps_port<N>_mutex``, which only locks the
  opening of the port: it is opened and closed at once, so no process maps or holds it.

(A ``_sl`` file is made and unlinked while a port opens.) A participant that exits
cleanly removes all of these, except the ports and semaphores a killed peer still
counted as open; one killed with SIGKILL leaves them all behind (about 0.6 MB). A peer
that lives on removes some of a dead participant's files (its segment, its ports on
exit), never its own ports that the dead one counted, nor their semaphores.

The orchestrator notes which files each of its processes maps or holds open while it
runs (`files_of`), and after the run passes those of the processes that were killed to
`remove_unused`, which removes each of them with its lock files and semaphore, only
when no living process maps or holds any of them, so a file of another run (a pool
port that another participant took over, a port a live peer still writes to) is never
touched.
"""

import os

SHM = '/dev/shm'
PREFIX = 'fastrtps_'
SEMAPHORE = 'sem.'
# Files that belong to a segment or port: its lock files and the semaphore of its mutex.
LOCK_SUFFIXES = ('_el', '_sl')
MUTEX_SUFFIX = '_mutex'


def base_name(path):
    """
    Return the segment or port ``path`` belongs to, or None if it is no Fast DDS file.

    ``/dev/shm/fastrtps_port7000_el`` and ``/dev/shm/sem.fastrtps_port7000_mutex``
    belong to ``/dev/shm/fastrtps_port7000``.
    """
    directory, name = os.path.split(path)
    if directory != SHM:
        return None
    if name.startswith(SEMAPHORE + PREFIX) and name.endswith(MUTEX_SUFFIX):
        name = name[len(SEMAPHORE):-len(MUTEX_SUFFIX)]
    elif not name.startswith(PREFIX):
        return None
    else:
        for suffix in LOCK_SUFFIXES:
            if name.endswith(suffix):
                name = name[:-len(suffix)]
                break
    return os.path.join(SHM, name) if len(name) > len(PREFIX) else None


def companions(base):
    """Return every file of segment or port ``base``: itself, its locks, its semaphore."""
    name = os.path.basename(base)
    return {base, *(base + suffix for suffix in LOCK_SUFFIXES),
            os.path.join(SHM, SEMAPHORE + name + MUTEX_SUFFIX)}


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
    """Return the files that a living process maps or holds open."""
    used = set()
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            used |= files_of(int(entry))
    return used


def remove_unused(paths):
    """
    Remove the files of the segments and ports of ``paths`` that no living process uses.

    Every path stands for its segment or port with all its files (`companions`): the
    file itself, its ``_el`` and ``_sl`` locks and its ``sem.*_mutex`` semaphore. Those
    are removed together, and only if no living process maps or holds open any of them
    (the semaphore is never held: it goes with its port). Paths that are no Fast DDS
    file are ignored. Return the removed files, sorted.
    """
    bases = {base for base in map(base_name, paths or ()) if base is not None}
    if not bases:
        return []
    used = _in_use()
    removed = []
    for base in sorted(bases):
        group = companions(base)
        if group & used:
            continue
        # The segment or port first, its locks and semaphore last, as Fast DDS does.
        for path in sorted(group, key=lambda path: path != base):
            try:
                os.remove(path)
            except OSError:  # already gone, or not ours to remove
                continue
            removed.append(path)
    return sorted(removed)
