"""
Readiness and calls: a run starts once every node and the recorder have matched.

Every node must have matched its inputs and the recorder every publisher; in real time
every vehicle must have published its first state too (a vehicle holds it until its
readers have matched: the leader must not drive off without it). The orchestrator's
service calls are resent while they may be lost.

A mixin of `cfc_bringup.runner.Run`.
"""

import time

from cfc_common.lockstep import ACK_TOPIC, START_SERVICE
from cfc_common.status import MATCHED_KEY, WAITS_KEY
from cfc_common.topics import (CHANGE_SERVICE, CLOCK_TOPIC, command_topic, ENERGY_TOPIC,
                               OBSTACLES_TOPIC, odom_topic, odometry_readers, path_topic,
                               run_topics, start_service, TRANSITION_TOPIC,
                               vehicle_state_topic)
from cfc_msgs.msg import VehicleState
from std_srvs.srv import Trigger

from .nodes import RECORDER_NODE

# [s] for every node to match: some 30 processes starting beside other work on 2 cores
# (two runs side by side, another run, two busy loops) were not ready after 60 s.
READY_TIMEOUT = 120.0
CALL_TIMEOUT = 60.0  # [s] for a node's service to answer the orchestrator
START_RESEND = 5.0  # [s] without an answer before a start request goes again


class Readiness:
    """Waiting until the graph is ready, and calling its services (`Run`)."""

    def _watch_first_states(self):
        """
        In real time, subscribe to each vehicle's state until its first one is in.

        Its ``vehicle_state`` (the diagnostics, from the first step on), not its odometry:
        a vehicle holds its first state until a number of odometry subscriptions have
        matched, and one of the orchestrator's would count among them.
        """
        self.first_states = set()
        self.first_state_watches = []
        if self.experiment.clock == 'lockstep' or not self.experiment.diagnostics_rate > 0:
            return  # lockstep: the first state waits for the clock; else none to see
        for name in self.experiment.formation.vehicles:
            self.first_state_watches.append(self.node.create_subscription(
                VehicleState, vehicle_state_topic(name),
                lambda _, name=name: self.first_states.add(name), 10, raw=True))

    def _missing_inputs(self):
        """Return what is not matched yet, or an empty list when every node is ready."""
        node = self.node
        formation = self.experiment.formation
        missing = []

        def subscribers(topic):
            return {(info.node_namespace, info.node_name)
                    for info in node.get_subscriptions_info_by_topic(topic)}

        for name in formation.vehicles:
            odom, command = odom_topic(name), command_topic(name)
            if node.count_publishers(odom) == 0:
                missing.append(f'{odom} has no publisher')
            if node.count_subscribers(command) == 0:
                missing.append(f'{command} has no subscriber')
            if node.count_publishers(command) == 0:
                missing.append(f'{command} has no publisher')
        expected = odometry_readers(formation, self.experiment.pacing is not None)
        self.seen_readers = {}  # what the graph shows of a topic some reader is missing on
        for name in formation.vehicles:
            if name in self.first_states:
                # In real time a vehicle publishes its first state only once as many
                # subscriptions as its run has readers have matched its odometry
                # (``wait_for_readers``, DDS's own count of matches): they are in, however
                # late this node's graph names them (twice it had not after 120 s, while
                # the nodes' data flowed).
                continue
            odom = odom_topic(name)
            readers = subscribers(odom)
            for reader in expected[name]:  # the recorder's: below
                namespace, _, node_name = reader.rpartition('/')
                if reader != '/' + RECORDER_NODE and (namespace or '/', node_name) \
                        not in readers:
                    missing.append(f'{reader} does not receive {odom}')
                    self.seen_readers[odom] = readers
        if node.count_publishers(ENERGY_TOPIC) == 0:
            missing.append(f'{ENERGY_TOPIC} has no publisher')
        # The monitor draws the path from its first markers on: it must have the latched
        # path before the first step (in lockstep the markers are compared run to run).
        if ('/', 'formation_monitor') not in subscribers(path_topic(formation.leader)):
            missing.append(f'the monitor does not receive {path_topic(formation.leader)}')
        for topic in (OBSTACLES_TOPIC, TRANSITION_TOPIC):
            if node.count_publishers(topic) == 0:
                missing.append(f'{topic} has no publisher')
            for follower in formation.followers:
                if (f'/{follower}', 'follower') not in subscribers(topic):
                    missing.append(f'{follower} does not receive {topic}')
        if (f'/{formation.leader}', 'leader') not in subscribers(OBSTACLES_TOPIC):
            missing.append(f'{formation.leader} does not receive {OBSTACLES_TOPIC}')
        if self.experiment.changes and not self.change_client.service_is_ready():
            missing.append(f'{CHANGE_SERVICE} is not available')
        # Matched, as the recorder's own subscriptions count them (its /diagnostics): a
        # publisher on this node's graph may not have matched the recorder yet, and what
        # it sends until then is not in the bag. Each of the run's topics has a publisher
        # of the run, which this graph may not show yet (another host's, on a busy
        # machine): at least one.
        for topic in self.expected_topics():
            publishers = max(1, node.count_publishers(topic))
            matched = self.recorder_matched.get(topic)
            if matched is None:
                missing.append(f'the recorder does not record {topic}')
            elif matched < publishers:
                missing.append(f'the recorder has matched {matched} of the {publishers} '
                               f'publishers of {topic}')
        if not self.start_client.service_is_ready():
            missing.append(f'{start_service(formation.leader)} is not available')
        if self.first_state_watches:
            for name in formation.vehicles:
                if name not in self.first_states:
                    missing.append(f'/{name}/vehicle_sim has not published its first state')
        if self.clock is not None:
            if not self.clock_client.service_is_ready():
                missing.append(f'{START_SERVICE} is not available')
            acknowledging = {f'{info.node_namespace.rstrip("/")}/{info.node_name}'
                             for info in node.get_publishers_info_by_topic(ACK_TOPIC)}
            for name in self.participants + ['/' + RECORDER_NODE]:
                if name not in acknowledging:
                    missing.append(f'{name} does not acknowledge steps yet')
            ticking = subscribers(CLOCK_TOPIC)
            for name in formation.vehicles:
                if (f'/{name}', 'vehicle_sim') not in ticking:
                    missing.append(f'/{name}/vehicle_sim does not receive {CLOCK_TOPIC}')
        return missing

    def expected_topics(self):
        formation = self.experiment.formation
        topics = run_topics(formation)
        if self.experiment.clock == 'lockstep':
            topics.append(CLOCK_TOPIC)
        return topics

    def _wait_until_ready(self):
        deadline = time.monotonic() + READY_TIMEOUT
        while True:
            self._check()
            missing = self._missing_inputs()
            if not missing:
                for watch in self.first_state_watches:
                    self.node.destroy_subscription(watch)
                self.first_state_watches = []
                # Every node of the run was matched, the other hosts' too: from now on
                # their leaving the graph ends this host's part (`_watch_peers`), even
                # where its periodic look came too late to see them (a busy host).
                self._peers_seen = bool(self.peers)
                return
            if time.monotonic() > deadline:
                # What the graph showed instead, for whoever reads the log: the nodes may
                # have matched (their data flows) while this node's graph lacks them.
                for topic, readers in self.seen_readers.items():
                    self.log(f'{self.experiment.name}: the graph shows as readers of {topic}: '
                             + (', '.join(f'{namespace.rstrip("/")}/{node_name}'
                                          for namespace, node_name in sorted(readers))
                                or 'none'))
                raise RuntimeError(f'nodes not ready after {READY_TIMEOUT:g} s: '
                                   + '; '.join(missing[:5]))
            # The shared-memory files of a node killed before the start are known too.
            self._sample()
            self._spin(0.1)

    def _on_diagnostics(self, message):
        """Keep what the recorder matched, and what each node's lockstep step waits for."""
        for status in message.status:
            recorder = status.name == '/' + RECORDER_NODE
            for pair in status.values:
                if recorder and pair.key.startswith(MATCHED_KEY):
                    self.recorder_matched[pair.key[len(MATCHED_KEY):]] = int(pair.value)
                elif pair.key == WAITS_KEY:
                    if pair.value:
                        self.stall[status.name] = pair.value
                    else:
                        self.stall.pop(status.name, None)

    def _call(self, client, request, what, resend=None):
        """
        Return the response of a service call, spinning; RuntimeError after a while.

        ``resend`` [s]: for an idempotent service, the request goes again after each such
        wait. A server sends its response once, and drops it when it has not matched the
        client's response reader yet: on a busy machine (beside another run over DDS) a
        start request was answered into the void and the run failed 60 s later.
        """
        futures = [client.call_async(request)]
        # Generous: a service seen on the graph may still be matching its client, which
        # on a busy machine (two runs side by side beside other work) took over 10 s.
        start = time.monotonic()
        deadline = start + CALL_TIMEOUT
        while not any(future.done() for future in futures):
            self._check()
            now = time.monotonic()
            if now > deadline:
                raise RuntimeError(f'{what} did not answer in {CALL_TIMEOUT:g} s')
            if resend is not None and now > start + resend * len(futures):
                futures.append(client.call_async(request))
            self._spin(0.05)
        answered = next(future for future in futures if future.done())
        for future in futures:
            if future is not answered:
                client.remove_pending_request(future)
        return answered.result()

    def _call_start(self, client, what):
        # Starting is idempotent (the leader: "already driving", the clock: "running").
        result = self._call(client, Trigger.Request(), f"the {what}'s start service",
                            resend=START_RESEND)
        if not result.success:
            raise RuntimeError(f'the {what} refused to start: {result.message}')
