"""
A node's reading of the vehicles' odometry as map poses (REP-105: map -> odom -> base_link).

Each vehicle's odometry is in its odom frame ``<v>/odom``; map -> ``<v>/odom`` is on
``/tf_static`` (latched: the vehicle's simulator publishes it from its start, or a
localiser that owns it). `MapOdometry` subscribes to ``/tf_static`` as tf2_ros's listener
does (reliable, transient local, depth 100) and turns each odometry message into the
map state (t [ns], x [m], y [m], yaw [rad], forward speed [m/s]) a core takes, composing
the message's pose with its frame's transform (`cfc_core.frames`). Odometry in ``map``
itself needs none. A message whose frame has no transform yet is held (`FrameChain`) and
handed on, in order, once it comes: a lockstep step waits for it, and no state is lost to
the order in which discovery delivers the two topics.

Odometry without a frame (an empty ``header.frame_id``) has no pose to take: it is
dropped and counted on the node's `DroppedInputs`. So is a ``/tf_static`` message with
a transform from map that is not finite (or not a rotation), whole, as every other bad
input; the transforms held are kept.
"""

from cfc_core.frames import FrameChain
from tf2_msgs.msg import TFMessage

from .conversions import map_transforms_of
from .odometry_wire import frame_of_cdr, odometry_of_cdr
from .qos import TF_STATIC_LISTENER_QOS
from .topics import TF_STATIC_TOPIC


class MapOdometry:
    """The map states of raw odometry messages, for the callbacks of one node."""

    def __init__(self, node, dropped):
        self.node = node
        self.dropped = dropped  # the node's `cfc_common.conversions.DroppedInputs`
        self.chain = FrameChain()
        self._frames = {name.encode(): frame for name, frame in self.chain.frames.items()}
        node.create_subscription(TFMessage, TF_STATIC_TOPIC, self._on_static,
                                 TF_STATIC_LISTENER_QOS)

    def reader(self, topic, handler):
        """
        Return a raw callback of ``topic`` that calls ``handler(state)`` with the map state.

        At once, or once its frame's transform has come. Odometry without a frame is
        dropped and counted on ``topic``.
        """
        def on_odometry(data):
            frame = self._frames.get(frame_of_cdr(data))
            if frame is None:
                self._hold(topic, data, handler)
                return
            handler(_map_state(frame, data))

        return on_odometry

    def _hold(self, topic, data, handler):
        name = frame_of_cdr(data).decode(errors='replace')
        if not name:  # no frame is no pose (REP-105): dropped, as every bad input
            self.dropped.drop(topic, 'odometry without a header.frame_id')
            self.node.get_logger().warning(self.dropped.line(topic), throttle_duration_sec=1.0)
            return
        if self.chain.hold(name, (data, handler)):
            self.node.get_logger().info(f'holding odometry in {name} until {TF_STATIC_TOPIC} '
                                        f'gives map -> {name}')

    def _on_static(self, message):
        transforms = self.dropped.take(TF_STATIC_TOPIC, map_transforms_of, message)
        if transforms is None:
            self.node.get_logger().warning(self.dropped.line(TF_STATIC_TOPIC),
                                           throttle_duration_sec=1.0)
            return
        for name, x, y, yaw in transforms:
            released = self.chain.take(name, x, y, yaw)
            frame = self._frames[name.encode()] = self.chain.get(name)
            if released:
                self.node.get_logger().info(f'map -> {name} is in: {len(released)} held '
                                            f'states taken')
            for data, handler in released:
                handler(_map_state(frame, data))


def _map_state(frame, data):
    """Return the map state of serialized odometry in ``frame`` (map -> its frame)."""
    t_ns, x, y, yaw, speed = odometry_of_cdr(data)
    return (t_ns, *frame.to_parent(x, y, yaw), speed)
