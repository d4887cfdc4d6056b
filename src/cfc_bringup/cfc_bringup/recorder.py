"""
The recorder: every topic on the ROS graph into one rosbag2 MCAP bag (`bag.BagWriter`).

Like ``ros2 bag record --all``: topics are discovered every ``discovery_period`` and
recorded from the moment they appear, with a raw subscription whose QoS matches what
the publishers offer (reliable only if all of them are, transient-local only if all of
them are, so a latched path recorded late still arrives). Payloads are written as
received (CDR); the log time is the node's clock at reception (the simulation's with
``use_sim_time``), the publish time the source timestamp. Hidden topics (a name part
that starts with ``_``, such as ``/_lockstep/ack``) are left out, as ``--all`` does.

On ``/diagnostics`` (`cfc_common.status`) the recorder reports, for every topic it
records, how many publishers its subscription has *matched* (key ``matched <topic>``): a
publisher the graph shows is not yet one whose messages arrive, so the orchestrator
starts a run only once every publisher it sees has matched the recorder, and the bag
holds every vehicle's first state. The report goes out once a second and at once when a
new topic is subscribed to or a count changes.

With the ``lockstep`` parameter the recorder is a lagging participant of a lockstep run
(`cfc_common.lockstep`): after writing each ``/clock`` it acknowledges that step,
so the clock never runs so far ahead that the recorder's histories overflow.

`RecorderLoop` spins it (``Recorder.spin``): rclpy's executors build a new wait set and
a task for every message, most of the recorder's time; the loop keeps one wait set and,
after each wait, takes every message waiting on each ready subscription and writes them
in one go. Any executor can still spin a `Recorder` (the subscriptions' callbacks record
one message each), only slower.
"""

import struct
import time

from builtin_interfaces.msg import Time
from cfc_bag.bag import qos_to_dict
from cfc_bag.msgdefs import message_class
from cfc_common.conversions import stamp_to_ns
from cfc_common.lockstep import Acknowledger
from cfc_common.ros_parameters import declare_value
from cfc_common.status import MATCHED_KEY, OK, StatusReporter
from cfc_common.topics import CLOCK_TOPIC
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.subscription import Subscription
from rclpy.utilities import timeout_sec_to_nsec
from rclpy.waitable import NumberOfEntities

NODE_NAME = 'cfc_recorder'
DEPTH = 1000
DRAIN_AT_STOP = 2.0  # [s] at most of taking what waits when the recorder stops


def adapted_qos(profiles, depth=100):
    """Return the subscription QoS that matches every offered profile, as rosbag2 does."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def is_hidden(topic):
    """Return True for a hidden topic: one with a name part that starts with ``_``."""
    return any(part.startswith('_') for part in topic.split('/'))


def clock_stamp(data):
    """Return the time of a serialized rosgraph_msgs/Clock (CDR) as builtin_interfaces/Time."""
    order = '<' if data[1] & 1 else '>'  # encapsulation: CDR_LE = 0x0001, CDR_BE = 0x0000
    sec, nanosec = struct.unpack_from(order + 'iI', data, 4)
    return Time(sec=sec, nanosec=nanosec)


class Recording:
    """One recorded topic: its subscription, its bag topic and its sequence number range."""

    def __init__(self, subscription, entry, sequence, acknowledge):
        self.subscription = subscription
        self.entry = entry
        self.sequence = sequence  # [first, last] publication sequence number seen
        self.acknowledge = acknowledge  # a lockstep /clock: acknowledge each one


class Recorder(Node):
    """Subscribes to every topic that has a publisher and writes it to ``writer``."""

    def __init__(self, writer, discovery_period=0.2, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.writer = writer
        self.subscriptions_by_topic = {}
        self.recordings = []
        self.skipped = set()
        self.sequences = {}  # topic -> [first, last] publication sequence number seen
        self.multi_publisher = set()
        self.declare_parameter('lockstep', False)
        self.lockstep = Acknowledger(self) if self.get_parameter('lockstep').value else None
        self.depth = declare_value(
            self, 'depth', DEPTH, 'History depth of every recording subscription: the '
            'messages of one topic that wait for the recorder while it is off the CPU.',
            (1, 100_000))
        self.status = StatusReporter(self, '', self._assess)
        self.matched_reported = None
        self.discover()
        # Discovery runs on wall time even with use_sim_time: topics appear before /clock.
        self.create_timer(discovery_period, self.discover,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def matched(self):
        """Return topic -> the publishers its recording subscription has matched."""
        return {topic: subscription.get_publisher_count()
                for topic, subscription in self.subscriptions_by_topic.items()}

    def _assess(self):
        """Return the recorder's level, message and key values for /diagnostics."""
        matched = self.matched()
        values = {f'{MATCHED_KEY}{topic}': count for topic, count in sorted(matched.items())}
        return OK, f'recording {len(matched)} topics', values

    def discover(self):
        """Subscribe to every new topic; report the matched publishers when they change."""
        self._subscribe_new()
        matched = self.matched()
        if matched != self.matched_reported:
            self.matched_reported = matched
            self.status.report()

    def _subscribe_new(self):
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subscriptions_by_topic or topic in self.skipped:
                continue
            if is_hidden(topic):
                self.skipped.add(topic)
                continue
            if len(types) != 1:
                self.get_logger().warning(f'not recording {topic}: it has several types '
                                          f'({", ".join(types)})')
                self.skipped.add(topic)
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            if len(publishers) > 1:
                self.multi_publisher.add(topic)
            type_name = types[0]
            try:
                cls = message_class(type_name)
                entry = self.writer.add_topic(
                    topic, type_name, [qos_to_dict(p.qos_profile) for p in publishers],
                    str(publishers[0].topic_type_hash))
            except (ImportError, AttributeError, LookupError, ValueError) as error:
                self.get_logger().error(f'not recording {topic}: {error}')
                self.skipped.add(topic)
                continue
            recording = Recording(None, entry, self.sequences.setdefault(topic, [None, None]),
                                  self.lockstep is not None and topic == CLOCK_TOPIC)
            recording.subscription = self.create_subscription(
                cls, topic, self._callback(recording), adapted_qos(
                    [p.qos_profile for p in publishers], self.depth), raw=True)
            self.subscriptions_by_topic[topic] = recording.subscription
            self.recordings.append(recording)
            self.get_logger().info(f'recording {topic} [{type_name}]')

    def _callback(self, recording):
        """Return the subscription's callback: one message, for rclpy's executors."""
        clock = self.get_clock()

        def on_message(data, info):
            self.store(recording, [(clock.now().nanoseconds, info['source_timestamp'], data)],
                       [info['publication_sequence_number']])
        return on_message

    def store(self, recording, records, numbers):
        """
        Write ``records`` of ``recording``: (log time [ns], source time [ns], CDR bytes).

        ``numbers`` are their publication sequence numbers (None where unknown).
        """
        self.writer.write_records(recording.entry, records)
        if recording.acknowledge:
            for _, _, data in records:
                self.lockstep.ack(stamp_to_ns(clock_stamp(data)))
        numbers = [number for number in numbers if number is not None]
        if numbers:
            sequence = recording.sequence
            first, last = min(numbers), max(numbers)
            if sequence[0] is None or first < sequence[0]:
                sequence[0] = first
            if sequence[1] is None or last > sequence[1]:
                sequence[1] = last

    def spin(self):
        """Record until shutdown (KeyboardInterrupt, ExternalShutdownException)."""
        loop = RecorderLoop(self)
        try:
            while True:
                loop.spin_once(loop.event_period)
        finally:
            try:
                loop.drain()
            finally:
                loop.destroy()

    def completeness(self):
        """
        Return topic -> {received, sent, completeness} for single-publisher topics.

        ``sent`` counts what the publisher sent from the first message the recorder got
        to the last, from the DDS publication sequence numbers, so a gap is a message
        the recorder lost. Topics with several publishers when they were found
        interleave their numbers and are left out.
        """
        result = {}
        for topic, (first, last) in self.sequences.items():
            if first is None or topic in self.multi_publisher:
                continue
            received = self.writer.topics[topic].count
            sent = last - first + 1
            result[topic] = {'received': received, 'sent': sent,
                             'completeness': received / sent}
        return result


class RecorderLoop:
    """
    Spins a `Recorder`: wait once, then take every message of each ready subscription.

    One wait set lives as long as the node's entities stay the same (it is built again
    when a timer or a service callback, discovery or a parameter change, adds or removes
    one); each wait re-adds the handles, which rcl needs.
    A recorded subscription is drained, up to ``drain_limit`` messages at a time, the
    messages taken written with `Recorder.store` in one go, each with the node's clock
    at its take as log time; the node's other subscriptions (the time source's
    ``/clock``) come first, so that clock is current. Timers and services (the
    parameter services) run as rclpy's executor runs them. Event handlers (incompatible
    QoS warnings) are polled every ``event_period`` [s] of wall time, and the bag is
    flushed when its flush period is over even if no message came. The SIGINT guard
    condition wakes the wait: SIGINT surfaces as KeyboardInterrupt, SIGTERM (the context
    shut down) as ExternalShutdownException, as with ``rclpy.spin``.

    A wait starts at least ``batch_period`` [s] after the last one did: a run's topics
    each bring 100 messages a second at their own instants, and woken for each, the
    loop spent more on waking than on recording (the recorder of a 10-robot run took
    21 % of a core for 2,300 messages a second). Batched, a wait takes what came in the
    meantime; a message waits that much longer to be written, well within the
    subscriptions' depth and the lockstep clock's lead.
    """

    def __init__(self, node, drain_limit=200, event_period=0.2, batch_period=0.005):
        self.node = node
        self.batch_period = batch_period
        self._last_wait = time.monotonic() - batch_period
        self.context = node.context
        self.drain_limit = drain_limit
        self.event_period = event_period
        self._sigint = SignalHandlerGuardCondition(self.context)
        self._clock = node.get_clock().handle
        self._next_events = time.monotonic()
        self._shape = None
        self._build()

    def _entities(self):
        node = self.node
        return (list(node.subscriptions), list(node.timers), list(node.services),
                list(node.waitables), list(node.clients), list(node.guards))

    def _identity(self):
        return tuple(id(entity) for entities in self._entities() for entity in entities)

    def _build(self):
        subscriptions, timers, services, waitables, clients, guards = self._entities()
        if clients or guards:
            raise ValueError('RecorderLoop serves no clients or guard conditions')
        self._shape = self._identity()
        recorded = {r.subscription.handle.pointer: r for r in self.node.recordings}
        others = [s for s in subscriptions if s.handle.pointer not in recorded]
        ordered = others + [r.subscription for r in self.node.recordings]
        self._subscription_handles = [s.handle for s in ordered]
        self._take = {}
        for sub in others:
            self._take[sub.handle.pointer] = self._taker(sub)
        for pointer, recording in recorded.items():
            self._take[pointer] = self._drainer(recording)
        self._timers = {t.handle.pointer: t for t in timers}
        self._services = {s.handle.pointer: s for s in services}
        self._wait_set = _rclpy.WaitSet(len(ordered), 1, len(timers), 0, len(services), 0,
                                        self.context.handle)
        self._waitables = waitables
        counts = NumberOfEntities()
        for waitable in waitables:
            counts += waitable.get_num_entities()
        self._event_set = _rclpy.WaitSet(
            counts.num_subscriptions, counts.num_guard_conditions, counts.num_timers,
            counts.num_clients, counts.num_services, counts.num_events, self.context.handle)

    def _drainer(self, recording):
        take = recording.subscription.handle.take_message
        msg_type = recording.subscription.msg_type
        now = self._clock.get_now
        store = self.node.store
        limit = self.drain_limit

        def drain():
            records = []
            numbers = []
            while len(records) < limit:
                taken = take(msg_type, True)
                if taken is None:
                    break
                data, info = taken
                records.append((now().nanoseconds, info['source_timestamp'], data))
                numbers.append(info['publication_sequence_number'])
            if records:
                store(recording, records, numbers)
            return len(records)
        return drain

    def drain(self, limit=DRAIN_AT_STOP):
        """
        Record what waits in the subscriptions' histories, at a stop.

        Until a pass takes none, for at most ``limit`` s (another host's publishers may
        still be sending). The orchestrator stops the recorder last, but a recorder that
        lags (nice +10, a busy machine) still holds the last steps' messages of the nodes
        stopped before it; without this they were lost (7 of f1's 81 states in a two-host
        run).
        """
        drainers = [self._take[pointer] for pointer in
                    (r.subscription.handle.pointer for r in self.node.recordings)
                    if pointer in self._take]  # one added since the last build: none yet
        end = time.monotonic() + limit
        while time.monotonic() < end and sum(drain() for drain in drainers):
            pass

    def _taker(self, sub):
        with_info = sub._callback_type is Subscription.CallbackType.WithMessageInfo

        def take():
            for _ in range(self.drain_limit):
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    return
                _run(sub.callback(*taken) if with_info else sub.callback(taken[0]))
        return take

    def spin_once(self, timeout_sec=None):
        """Wait up to ``timeout_sec`` (None: for ever) for work and do all that is ready."""
        pause = self._last_wait + self.batch_period - time.monotonic()
        if pause > 0.0:
            time.sleep(pause)
        self._last_wait = time.monotonic()
        wait_set = self._wait_set
        wait_set.clear_entities()
        for handle in self._subscription_handles:
            wait_set.add_subscription(handle)
        for timer in self._timers.values():
            wait_set.add_timer(timer.handle)
        for service in self._services.values():
            wait_set.add_service(service.handle)
        wait_set.add_guard_condition(self._sigint.handle)
        wait_set.wait(timeout_sec_to_nsec(timeout_sec))
        if not self.context.ok():
            raise ExternalShutdownException()
        take = self._take
        for pointer in wait_set.get_ready_entities('subscription'):
            take[pointer]()
        callbacks_ran = False  # a timer or a service may add or remove entities
        for pointer in wait_set.get_ready_entities('service'):
            callbacks_ran = True
            service = self._services[pointer]
            request, header = service.handle.service_take_request(service.srv_type.Request)
            if header is not None:
                service.send_response(service.callback(request, service.srv_type.Response()),
                                      header)
        for pointer in wait_set.get_ready_entities('timer'):
            timer = self._timers[pointer]
            if timer.handle.is_timer_ready():
                timer.handle.call_timer()
                _run(timer.callback())
                callbacks_ran = True
        self.node.writer.flush_if_due()
        if time.monotonic() >= self._next_events:
            self._next_events = time.monotonic() + self.event_period
            self._poll_events()
        if callbacks_ran and self._shape != self._identity():
            self._build()

    def _poll_events(self):
        event_set = self._event_set
        event_set.clear_entities()
        for waitable in self._waitables:
            waitable.add_to_wait_set(event_set)
        event_set.wait(0)
        for waitable in self._waitables:
            if waitable.is_ready(event_set):
                _run(waitable.execute(waitable.take_data()))

    def destroy(self):
        self._sigint.destroy()


def _run(result):
    """Run a callback's coroutine to its end (one that never suspends); ignore others."""
    if hasattr(result, 'send'):
        try:
            result.send(None)
        except StopIteration:
            return
        result.close()
