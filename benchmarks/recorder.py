"""
Recorder benchmark: synthetic publishers at a target rate, the real recorder, its figures.

    scripts/benchmark-recorder [--rate 20000] [--topics 20] [--publishers 2]
                               [--seconds 20] [--minutes M] [--type odometry|pose|mixed]
                               [--keep DIR]

Starts ``--publishers`` processes that publish pre-serialised messages (a raw publish:
no message is built or serialised in the loop) on ``--topics`` topics, reliable,
volatile, depth 100 (`cfc_common.qos.DATA_QOS`), at ``--rate`` messages per second in
total, and the recorder as a run starts it (``python -m cfc_bringup.record_main``), all
on a ROS domain of their own with discovery on this machine. After a warm-up the
publishers publish for ``--seconds`` (or ``--minutes``: the soak mode, for the memory
check), then the recorder is stopped with SIGINT and the bag is read. Prints:

- what the publishers achieved (messages/s in the measured window) and what the
  recorder got in that window (from the bag's log times);
- completeness: the recorder's own (DDS publication sequence numbers, the bag's
  ``cfc_recorder_completeness``) and the bag's count against what was published;
- the recorder's CPU [% of one core] over the window, from /proc/PID/stat;
- its resident memory (VmRSS, /proc/PID/status) over time and the growth per minute
  (least squares after the first minute), with the machine's load average.

Not part of the test suite; figures depend on the machine's load.
"""

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from cfc_bringup.domain import claim_domain
from mcap.reader import make_reader
import yaml

TICK = 0.005  # [s] the publishers' pacing step
TYPES = {
    'odometry': 'nav_msgs/msg/Odometry',
    'pose': 'geometry_msgs/msg/PoseStamped',
}


def topic_names(count):
    return [f'/bench/t{index:03d}' for index in range(count)]


def topic_types(count, kind):
    if kind == 'mixed':
        kinds = ['odometry', 'pose']
        return [TYPES[kinds[index % 2]] for index in range(count)]
    return [TYPES[kind]] * count


# --- the publisher process ---------------------------------------------------------

def publish(topics, types, rate, measure_at, seconds, linger):
    """
    Publish raw messages on ``topics`` at ``rate`` [1/s] in total; print a JSON report.

    The measured window starts at the wall time ``measure_at`` [s] (the same for every
    publisher process) and lasts ``seconds``. The report has its wall times [ns] and,
    per topic, the number of messages published before it, in it, and in all.
    """
    import rclpy
    from cfc_common.qos import DATA_QOS
    from rclpy.serialization import serialize_message

    from cfc_bag.msgdefs import message_class

    rclpy.init()
    node = rclpy.create_node(f'bench_publisher_{os.getpid()}')
    publishers, payloads = [], []
    for topic, type_name in zip(topics, types):
        cls = message_class(type_name)
        message = cls()
        message.header.frame_id = 'map'
        publishers.append(node.create_publisher(cls, topic, DATA_QOS))
        payloads.append(serialize_message(message))
    per_topic = rate / len(topics)
    counts = [0] * len(topics)
    start = time.monotonic()
    measure_from = start + (measure_at - time.time())
    end = measure_from + seconds
    before = None
    window = {}
    due = 0.0
    next_tick = start
    try:
        while True:
            now = time.monotonic()
            if before is None and now >= measure_from:
                before = list(counts)
                window['start_ns'] = time.time_ns()
            if now >= end:
                window['end_ns'] = time.time_ns()
                break
            due = (now - start) * per_topic
            for index, publisher in enumerate(publishers):
                payload = payloads[index]
                while counts[index] < due:
                    publisher.publish(payload)
                    counts[index] += 1
            next_tick += TICK
            delay = next_tick - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_tick = time.monotonic()
        time.sleep(linger)  # reliable: let the last messages be acknowledged
    except KeyboardInterrupt:
        pass
    finally:
        if before is None:
            before = list(counts)
            window['start_ns'] = time.time_ns()
        window.setdefault('end_ns', time.time_ns())  # interrupted: the window so far
        report = {'topics': {topic: {'before': before[index],
                                     'window': counts[index] - before[index],
                                     'total': counts[index]}
                             for index, topic in enumerate(topics)},
                  **window}
        print(json.dumps(report), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()


# --- /proc sampling -------------------------------------------------------------------

def cpu_seconds(pid):
    """Return utime + stime [s] of process ``pid`` (its threads included)."""
    with open(f'/proc/{pid}/stat') as handle:
        fields = handle.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def rss_kib(pid):
    with open(f'/proc/{pid}/status') as handle:
        for line in handle:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    return 0


def load_average():
    with open('/proc/loadavg') as handle:
        return ' '.join(handle.read().split()[:3])


def slope_per_minute(samples):
    """Least-squares slope of (t [s], value) samples, per minute."""
    if len(samples) < 3:
        return float('nan')
    n = len(samples)
    mean_t = sum(t for t, _ in samples) / n
    mean_v = sum(v for _, v in samples) / n
    var = sum((t - mean_t) ** 2 for t, _ in samples)
    if var == 0:
        return float('nan')
    return 60 * sum((t - mean_t) * (v - mean_v) for t, v in samples) / var


# --- reading the bag ------------------------------------------------------------------

def bag_figures(folder, start_ns, end_ns):
    """Return ({topic: messages in the window}, {topic: all messages}, completeness data)."""
    with open(os.path.join(folder, 'metadata.yaml')) as handle:
        info = yaml.safe_load(handle)['rosbag2_bagfile_information']
    completeness = json.loads((info.get('custom_data') or {}).get(
        'cfc_recorder_completeness', '{}'))
    in_window, total = {}, {}
    name = [f for f in os.listdir(folder) if f.endswith('.mcap')][0]
    with open(os.path.join(folder, name), 'rb') as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        for channel_id, count in summary.statistics.channel_message_counts.items():
            total[summary.channels[channel_id].topic] = count
        for _, channel, message in reader.iter_messages(starting_at=start_ns,
                                                        ending_before=end_ns,
                                                        log_time_order=False):
            in_window[channel.topic] = in_window.get(channel.topic, 0) + 1
    return in_window, total, completeness


# --- the benchmark --------------------------------------------------------------------

def run(args):
    topics = topic_names(args.topics)
    types = topic_types(args.topics, args.type)
    seconds = args.minutes * 60 if args.minutes else args.seconds
    groups = [list(range(index, args.topics, args.publishers))
              for index in range(min(args.publishers, args.topics))]
    workdir = tempfile.mkdtemp(prefix='cfc-bench-recorder-')
    bag = os.path.join(args.keep or workdir, 'bag')
    claim = claim_domain()
    env = claim.env()
    env['PYTHONUNBUFFERED'] = '1'
    print(f'# recorder benchmark: {args.rate} msg/s on {args.topics} topics ({args.type}), '
          f'{len(groups)} publisher processes, {seconds:g} s measured after '
          f'{args.warmup:g} s warm-up; ROS domain {claim.domain_id}; load {load_average()}',
          flush=True)
    recorder_log = open(os.path.join(workdir, 'recorder.log'), 'w')
    recorder = subprocess.Popen(
        [sys.executable, '-m', 'cfc_bringup.record_main', bag, *args.recorder_args],
        env=env, stdout=recorder_log, stderr=subprocess.STDOUT)
    time.sleep(args.recorder_start)
    publishers = []
    measure_at = time.time() + args.warmup + 1.0  # 1 s: the publishers' start-up
    for group in groups:
        rate = args.rate * len(group) / args.topics
        command = [sys.executable, '-m', 'benchmarks.recorder', '--publish',
                   '--rate', repr(rate), '--measure-at', repr(measure_at),
                   '--seconds', repr(seconds), '--topic-list',
                   ','.join(topics[i] for i in group), '--type-list',
                   ','.join(types[i] for i in group)]
        publishers.append(subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                                           text=True))
    samples = []  # (t [s] from the window's start, rss [KiB], cpu [s])
    measure_from = time.monotonic() + (measure_at - time.time())
    start = time.monotonic()
    window_cpu = [None, None]
    try:
        next_sample = start
        next_print = measure_from + 60
        while any(p.poll() is None for p in publishers):
            now = time.monotonic()
            if now >= next_sample:
                if recorder.poll() is not None:
                    print(f'recorder exited early with code {recorder.returncode}')
                    break
                cpu = cpu_seconds(recorder.pid)
                rss = rss_kib(recorder.pid)
                if now >= measure_from:
                    samples.append((now - measure_from, rss, cpu))
                    if window_cpu[0] is None:
                        window_cpu[0] = (now, cpu)
                    if now <= measure_from + seconds:
                        window_cpu[1] = (now, cpu)
                next_sample += args.sample_period
            if args.minutes and now >= next_print and samples:
                t, rss, _ = samples[-1]
                print(f'  {t / 60:5.1f} min: recorder RSS {rss / 1024:7.1f} MiB, '
                      f'load {load_average()}', flush=True)
                next_print += 60
            time.sleep(0.05)
    finally:
        reports = []
        for process in publishers:
            out, _ = process.communicate()
            lines = [line for line in out.splitlines() if line.startswith('{')]
            reports.append(json.loads(lines[-1]) if lines else None)
        load = load_average()
        if recorder.poll() is None:
            recorder.send_signal(signal.SIGINT)
        recorder.wait(timeout=60)
        recorder_log.close()
        claim.release()
    if None in reports:
        print('a publisher did not report')
        return 1
    start_ns = min(r['start_ns'] for r in reports)
    end_ns = max(r['end_ns'] for r in reports)
    window_s = (end_ns - start_ns) / 1e9
    published = {topic: value for r in reports for topic, value in r['topics'].items()}
    in_window, total, completeness = bag_figures(bag, start_ns, end_ns)
    sent_window = sum(v['window'] for v in published.values())
    got_window = sum(in_window.get(topic, 0) for topic in topics)
    sent_total = sum(v['total'] for v in published.values())
    got_total = sum(total.get(topic, 0) for topic in topics)
    print(f'publishers: {sent_window / window_s:9.0f} msg/s achieved '
          f'(target {args.rate}), {sent_total} messages in all')
    print(f'recorder:   {got_window / window_s:9.0f} msg/s received in the window '
          f'({got_window} of {sent_window} published there), {got_total} in the bag')
    worst = min((c['completeness'], topic) for topic, c in completeness.items()
                if topic in published) if completeness else (float('nan'), '-')
    lost = sum(c['sent'] - c['received'] for topic, c in completeness.items()
               if topic in published)
    print(f'completeness (DDS sequence numbers): worst {100 * worst[0]:.3f} % ({worst[1]}), '
          f'{lost} messages missing between the first and last received')
    missing_topics = [topic for topic in topics if topic not in completeness]
    if missing_topics:
        print(f'topics never recorded: {len(missing_topics)} ({", ".join(missing_topics[:5])})')
    if window_cpu[0] and window_cpu[1] and window_cpu[1][0] > window_cpu[0][0]:
        cpu = 100 * (window_cpu[1][1] - window_cpu[0][1]) / (window_cpu[1][0] - window_cpu[0][0])
        print(f'recorder CPU: {cpu:.0f} % of one core over the window')
    if samples:
        rss = [(t, r) for t, r, _ in samples if t <= seconds]
        steady = [(t, r) for t, r in rss if t >= min(60, seconds / 3)]
        growth = slope_per_minute(steady)
        base = steady[0][1] if steady else rss[0][1]
        print(f'recorder RSS: start {rss[0][1] / 1024:.1f} MiB, max '
              f'{max(r for _, r in rss) / 1024:.1f} MiB, end {rss[-1][1] / 1024:.1f} MiB; '
              f'growth {growth:+.0f} KiB/min ({100 * growth / base:+.3f} %/min, least squares '
              f'from t = {steady[0][0] if steady else 0:.0f} s)')
        if seconds < 120:
            print('  (a short run: that is start-up growth; --minutes 30 for the memory check)')
    print(f'load average at the end: {load}; recorder exit code {recorder.returncode}')
    if args.keep:
        shutil.copy(os.path.join(workdir, 'recorder.log'), args.keep)
        print(f'bag and recorder log kept in {args.keep}')
    shutil.rmtree(workdir, ignore_errors=True)
    return 0 if recorder.returncode == 0 else 1


def main(argv=None):
    parser = argparse.ArgumentParser(prog='benchmark-recorder',
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument('--rate', type=float, default=20000,
                        help='total messages per second (default 20000)')
    parser.add_argument('--topics', type=int, default=20, help='topics (default 20)')
    parser.add_argument('--publishers', type=int, default=2,
                        help='publisher processes (default 2)')
    parser.add_argument('--type', choices=['odometry', 'pose', 'mixed'], default='odometry',
                        help='message type (default odometry: about 700 bytes serialised)')
    parser.add_argument('--seconds', type=float, default=20,
                        help='measured duration [s] (default 20)')
    parser.add_argument('--minutes', type=float, default=0,
                        help='soak mode: measured duration [min], RSS printed every minute')
    parser.add_argument('--warmup', type=float, default=3.0,
                        help='seconds of publishing before the measurement (default 3)')
    parser.add_argument('--recorder-start', type=float, default=1.0,
                        help='seconds between starting the recorder and the publishers')
    parser.add_argument('--sample-period', type=float, default=1.0,
                        help='seconds between /proc samples (default 1)')
    parser.add_argument('--keep', metavar='DIR',
                        help='write the bag and the recorder log to DIR (new) and keep them')
    parser.add_argument('--recorder-args', nargs=argparse.REMAINDER, default=[],
                        help='arguments passed on to cfc_bringup.record_main (last)')
    # The publisher process (internal).
    parser.add_argument('--publish', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--measure-at', type=float, help=argparse.SUPPRESS)
    parser.add_argument('--topic-list', help=argparse.SUPPRESS)
    parser.add_argument('--type-list', help=argparse.SUPPRESS)
    parser.add_argument('--linger', type=float, default=1.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.publish:
        publish(args.topic_list.split(','), args.type_list.split(','), args.rate,
                args.measure_at, args.seconds, args.linger)
        return 0
    if args.rate <= 0 or args.topics < 1 or args.publishers < 1:
        parser.error('--rate, --topics and --publishers must be positive')
    if args.keep and os.path.exists(args.keep):
        parser.error(f'--keep {args.keep}: exists already')
    return run(args)


if __name__ == '__main__':
    sys.exit(main())
