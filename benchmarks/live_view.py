"""
Live view benchmark: the CPU a Foxglove live view adds to a real-time run (issue 29).

    scripts/benchmark-live-view [--pairs 2] [--seconds 30] [--output DIR]

The 3-robot wedge on the straight line over DDS in real time, ``--seconds`` of it, run
without and with ``--foxglove`` in turn (A B A B ...), the run with it watched by a client
subscribed to every channel (`websockets`, the protocol ``foxglove.sdk.v1``). Each run's
CPU is what ``run.json`` records for its processes (every node, the recorder and the
orchestrator's clock, user and system time at the end). Prints a Markdown table: each
run's CPU and the recorder's, the ratio with / without of each pair and the median of the
pair ratios (issue 29's target: at most 1.10), and the load average before each run. Run
it alone: it is a timing.
"""

from argparse import ArgumentParser
import asyncio
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading

TOP = os.environ.get('CFC_HOME', os.getcwd())
CONFIG = os.path.join(TOP, 'config')
PROTOCOL = 'foxglove.sdk.v1'


def _experiment(folder, seconds, output):
    path = os.path.join(folder, 'live.yaml')
    with open(path, 'w') as handle:
        handle.write(f'formation: {CONFIG}/formations/wedge3.yaml\n'
                     f'trajectory: {CONFIG}/trajectories/straight.yaml\n'
                     f'vehicle: {CONFIG}/vehicle.yaml\n'
                     f'damping: true\ncruise_speed: 2.5\ntime_limit: {seconds}\n'
                     f'output: {output}\n')
    return path


def _free_port():
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


async def _watch(url, counts):
    import websockets
    for _ in range(600):
        try:
            connection = await websockets.connect(url, subprotocols=[PROTOCOL],
                                                  max_size=None)
            break
        except OSError:
            await asyncio.sleep(0.1)
    else:
        return
    async with connection:
        try:
            async for frame in connection:
                if isinstance(frame, str):
                    message = json.loads(frame)
                    if message['op'] == 'advertise':
                        await connection.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                            {'id': c['id'], 'channelId': c['id']}
                            for c in message['channels']]}))
                else:
                    counts['messages'] = counts.get('messages', 0) + 1
        except websockets.ConnectionClosed:
            pass


def _run(folder, index, seconds, live):
    output = os.path.join(folder, f'run{index}')
    command = [sys.executable, '-m', 'cfc_bringup.run_main',
               _experiment(folder, seconds, output), '--no-progress']
    counts, watcher = {}, None
    if live:
        port = _free_port()
        command += ['--foxglove', str(port)]
        watcher = threading.Thread(target=lambda: asyncio.run(
            _watch(f'ws://127.0.0.1:{port}', counts)), daemon=True)
        watcher.start()
    load = os.getloadavg()[0]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if watcher is not None:
        watcher.join(30)
    with open(os.path.join(output, 'run.json')) as handle:
        cpu = json.load(handle)['cpu']
    total = sum(series[-1][1] for series in cpu.values())
    return {'load': load, 'cpu': total, 'recorder': cpu['recorder'][-1][1],
            'received': counts.get('messages')}


def main():
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--pairs', type=int, default=2)
    parser.add_argument('--seconds', type=float, default=30.0)
    parser.add_argument('--output', help='keep the runs here (default: a temporary folder)')
    args = parser.parse_args()
    folder = args.output or tempfile.mkdtemp(prefix='cfc-live-view-')
    os.makedirs(folder, exist_ok=True)
    print(f'{os.cpu_count()} cores; {args.seconds:g} s real-time runs of the 3-robot wedge, '
          f'without and with the live view in turn; runs in {folder}\n')
    print('| pair | load before | CPU without [s] | CPU with [s] | recorder without / with '
          '[s] | messages to the client | with / without |')
    print('|---|---|---|---|---|---|---|')
    ratios = []
    for pair in range(args.pairs):
        without = _run(folder, 2 * pair, args.seconds, False)
        with_view = _run(folder, 2 * pair + 1, args.seconds, True)
        ratio = with_view['cpu'] / without['cpu']
        ratios.append(ratio)
        print(f'| {pair + 1} | {without["load"]:.2f}, {with_view["load"]:.2f} | '
              f'{without["cpu"]:.2f} | {with_view["cpu"]:.2f} | {without["recorder"]:.2f} / '
              f'{with_view["recorder"]:.2f} | {with_view["received"]} | {ratio:.3f} |',
              flush=True)
    print(f'\nmedian with / without: {statistics.median(ratios):.3f} '
          f'(min {min(ratios):.3f}, max {max(ratios):.3f}; target <= 1.10)')


if __name__ == '__main__':
    main()
