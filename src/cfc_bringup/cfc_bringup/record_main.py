"""
Record every topic of the ROS graph into a rosbag2 bag with MCAP storage.

    scripts/cfc-record BAG_FOLDER [--foxglove PORT] [--ros-args ...]

Stops on SIGINT or SIGTERM and closes the bag (summary, footer, metadata.yaml). A write
that fails (a full disk) stops it too: the bag is closed with what reached the file, one
line says so, exit code 1. Exit code 2 on bad input (an existing, non-empty bag folder,
a ``--foxglove`` port that is taken or out of range). With ``--foxglove`` every recorded
message also goes out live to Foxglove clients (`cfc_bringup.live_view`).
"""

import argparse
import json
import signal
import sys

from cfc_bag.bag import BagWriteError, BagWriter
from cfc_common.teardown import bounded_teardown
import rclpy
from rclpy.executors import ExternalShutdownException

from .live_view import check_port, FoxgloveView
from .recorder import Recorder


def _close(view):
    if view is not None:
        view.close()


def main():
    parser = argparse.ArgumentParser(prog='cfc-record',
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument('bag', help='bag folder to create')
    parser.add_argument('--foxglove', type=int, metavar='PORT',
                        help='serve what is recorded live to Foxglove on this port')
    args, ros_args = parser.parse_known_args(rclpy.utilities.remove_ros_args(sys.argv)[1:])
    if ros_args:
        parser.error(f'unknown arguments: {" ".join(ros_args)}')
    view = None
    try:
        if args.foxglove is not None:
            view = FoxgloveView(check_port(args.foxglove), name='cfc recorder',
                                log=lambda text: print(f'cfc-record: {text}', file=sys.stderr,
                                                       flush=True))
            print(f'cfc-record: live view for Foxglove at {view.url} ({view.app_url})',
                  file=sys.stderr, flush=True)
        writer = BagWriter(args.bag, mirror=view)
    except BagWriteError as error:  # no room for the bag to start
        print(f'cfc-record: {error}', file=sys.stderr)
        _close(view)
        return 1
    except (OSError, ValueError) as error:  # LiveViewError too
        print(f'cfc-record: {error}', file=sys.stderr)
        _close(view)
        return 2
    rclpy.init(args=sys.argv)
    node = None
    failed = None
    try:
        node = Recorder(writer)
        # Its own loop (recorder.RecorderLoop), not an executor: the SingleThreadedExecutor
        # spent most of its time building wait sets, and rclpy's EventsExecutor (7.1.6)
        # never calls a callback that takes the message info, which holds the source
        # timestamp and the sequence number the completeness is measured with.
        node.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BagWriteError as error:  # the writer has closed the bag with what it could
        failed = error
    finally:
        # Closing must not be cut short by a second signal. The handlers come back after
        # it: a caller in the same process (a test) and every child it starts later would
        # otherwise ignore SIGINT and SIGTERM for good (SIG_IGN is inherited across exec).
        previous = {sig: signal.signal(sig, signal.SIG_IGN)
                    for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            if node is not None:
                writer.custom_data['cfc_recorder_completeness'] = json.dumps(
                    node.completeness(), sort_keys=True)
            try:  # the bag first: the participant's teardown is bounded, not sure
                writer.close()
            except BagWriteError as error:
                failed = error
            _close(view)
            with bounded_teardown():
                if node is not None:
                    node.destroy_node()
                rclpy.try_shutdown()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    if failed is not None:
        print(f'cfc-record: {failed}', file=sys.stderr)
        return 1
    if view is not None:
        print(f'cfc-record: {view.report()}', file=sys.stderr)
    counts = ', '.join(f'{t.name} {t.count}' for t in writer.topics.values())
    print(f'cfc-record: wrote {sum(t.count for t in writer.topics.values())} messages '
          f'to {writer.path} ({counts})', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
