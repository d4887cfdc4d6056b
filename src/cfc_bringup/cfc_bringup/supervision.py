"""
Supervising a run's processes: deaths, intruders, peers on other hosts, memory and CPU.

A mixin of `cfc_bringup.runner.Run`.
"""

import os
import time

from cfc_common.topics import command_intruders, command_topic, controller_node

from .processes import status_kib
from .shm import files_of, remove_unused

# Resident memory and CPU time of every process are sampled this often [s] (run.json,
# "memory" [s, KiB] and "cpu" [s, CPU s]).
MEMORY_PERIOD = 5.0
# How often [s, wall] the orchestrator looks for nodes commanding a vehicle not theirs.
WATCH_PERIOD = 0.5
# A host that runs part of a run fails when the others' nodes are gone this long [s, wall].
PEERS_GONE = 5.0


class Interrupted(Exception):
    """The user asked the run to stop (SIGINT or SIGTERM to the orchestrator)."""


class Supervision:
    """What the orchestrator watches while a run goes (`Run`)."""

    def _check(self):
        if self._interrupted:
            raise Interrupted()
        self._note_deaths()
        if self.failures:
            raise RuntimeError('; '.join(self.failures))
        self._watch_peers()

    def _note_deaths(self):
        """Name in ``failures``, once each, the processes that ended unasked."""
        for process in self.processes:
            if process.name not in self._dead and process.died():
                self._dead.add(process.name)
                self.failures.append(f'{process.name} exited with code {process.poll()} '
                                     f'(log: {process.log_path})')

    def _sample(self, force=False):
        """Note each process's shared-memory files and resident memory, now and then."""
        now = time.monotonic()
        if not force and self._last_sample is not None \
                and now - self._last_sample < MEMORY_PERIOD:
            return
        self._last_sample = now
        for process in self.processes:
            if process.pid is None or process.poll() is not None:
                continue
            self.shm_files.setdefault(process.name, set()).update(files_of(process.pid))
            rss = status_kib(process.pid, 'VmRSS')
            if rss is not None:
                self.memory.setdefault(process.name, []).append(
                    [round(now - self.started, 1), rss])
            cpu = _cpu_seconds(process.pid)
            if cpu is not None:
                self.cpu.setdefault(process.name, []).append(
                    [round(now - self.started, 2), round(cpu, 2)])

    def _watch_peers(self):
        """
        On a host that runs part of the run: fail once every node of the others has left.

        The other hosts end their part when they see the run end; a host that missed
        the last messages, or whose peers failed or were stopped, would otherwise wait
        for ever (or, in the middle of a call to one of them, for the call's timeout).
        """
        if not self.peers or getattr(self, 'node', None) is None \
                or time.monotonic() - self._last_peer_watch < WATCH_PERIOD:
            return
        now = self._last_peer_watch = time.monotonic()
        present = {f'{namespace.rstrip("/")}/{name}' for name, namespace
                   in self.node.get_node_names_and_namespaces()} & self.peers
        if present:
            self._peers_seen, self._peers_left = True, None
        elif self._peers_seen:
            if self._peers_left is None:
                self._peers_left = now
            elif now - self._peers_left > PEERS_GONE:
                raise RuntimeError(
                    f'the nodes of this run on other hosts ({", ".join(sorted(self.peers))}) '
                    f'left the graph at {self.sim_time:.2f} s simulated, before the run '
                    f'ended here')

    def _watch_commands(self):
        """Name, once each, the nodes other than its controller that command a vehicle."""
        now = time.monotonic()
        if now - self._last_watch < WATCH_PERIOD:
            return
        self._last_watch = now
        formation = self.experiment.formation
        for name in formation.vehicles:
            topic = command_topic(name)
            # named once the graph knows the intruder's name
            others = set(command_intruders(self.node.get_publishers_info_by_topic(topic),
                                           controller_node(formation, name)))
            new = others - set(self.intruders.get(topic, ()))
            if new:
                self.intruders.setdefault(topic, []).extend(sorted(new))
                self.log(f'{self.experiment.name}: ERROR: {", ".join(sorted(new))} '
                         f'publishes on {topic}: /{name}/vehicle_sim ignores its commands '
                         f'while it does (DDS is unauthenticated: see the README)')

    def _clean_shared_memory(self):
        """Remove the shared-memory files of our processes that were killed."""
        killed = set()
        for process in self.processes:
            code = process.poll()
            if code is not None and code < 0:  # ended by a signal: SIGKILL, SIGSEGV, ...
                killed |= self.shm_files.get(process.name, set())
        return remove_unused(killed)


def _cpu_seconds(pid):
    """Return the CPU time [s] a process has used (user and system), or None."""
    try:
        with open(f'/proc/{pid}/stat') as handle:
            fields = handle.read().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
