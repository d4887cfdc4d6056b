"""
Seeing a run: scripts/cfc-bag animate (a GIF from the bag alone), the Foxglove layout.

A real run (the 3-robot wedge for 4 s on the direct engine, through cfc-run) is
animated through the command a user runs; the frames are counted and looked at. The
layout in config/foxglove/ must name topics and fields that such a run records.
"""

import json
import os
import re
import subprocess

from cfc_analysis.analysis import read_run
from cfc_bringup.bag_main import main as bag_main
from cfc_bringup.run_main import main as run_main
from helpers.cli import call_main
import numpy as np
from PIL import Image
import pytest
from rosbags.highlevel import AnyReader

from test_bag import write_sample_bag
from test_system import experiment_file

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BAG = os.path.join(TOP, 'scripts', 'cfc-bag')
LAYOUT = os.path.join(TOP, 'config', 'foxglove', 'cfc.json')


@pytest.fixture(scope='module')
def run_folder(tmp_path_factory):
    """Record a 4 s run of the 3-robot wedge on the direct engine; return its folder."""
    tmp_path = tmp_path_factory.mktemp('seen')
    code, _, err = call_main(run_main, 'cfc-run', experiment_file(tmp_path, time_limit=4),
                             '--engine', 'direct', '--no-progress')
    assert code == 0, err
    return tmp_path / 'run'


@pytest.mark.system
def test_animate_renders_every_frame_of_a_run(run_folder, tmp_path):
    gif = tmp_path / 'run.gif'
    done = subprocess.run([BAG, 'animate', str(run_folder), '-o', str(gif),
                           '--fps', '5', '--speed', '1'], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert 'animate: ' in done.stderr  # the progress, a line per tenth off a terminal
    # The run's poses: 100 Hz from 0 to its 4 s limit, both ends included.
    data = read_run(str(run_folder / 'bag'))
    for name, series in data.poses.items():
        assert (series[0, 0], series[-1, 0], len(series)) == (0.0, 4.0, 401), name
    with Image.open(gif) as movie:
        assert movie.n_frames == 21  # one frame per 0.2 s of the 4 s run: 0, 0.2 ... 4.0
        movie.seek(0)
        first = np.asarray(movie.convert('RGB')).copy()
        movie.seek(movie.n_frames - 1)
        last = np.asarray(movie.convert('RGB'))
    assert np.any(first != last)  # the clock and the vehicles moved
    # The leader's body is drawn in its colour (#e6339a).
    magenta = np.all(np.abs(first.astype(int) - (0xe6, 0x33, 0x9a)) < 24, axis=-1)
    assert magenta.sum() > 10
    assert not list(tmp_path.glob('*.part*'))


def test_animate_refuses_a_bag_without_poses_and_an_unknown_format(tmp_path):
    write_sample_bag(tmp_path / 'bag', 3)
    for extra, message in (([], 'no vehicle poses'),
                           (['-o', str(tmp_path / 'x.avi')], 'a .gif or an .mp4')):
        code, _, err = call_main(bag_main, 'cfc-bag', 'animate', tmp_path / 'bag', *extra)
        assert code == 2
        assert message in err and 'Traceback' not in err
        assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / 'animation.gif').exists()


@pytest.mark.system
def test_the_foxglove_layout_shows_what_a_run_records(run_folder):
    with open(LAYOUT) as handle:
        layout = json.load(handle)
    panels = layout['configById']
    scene = next(config for key, config in panels.items() if key.startswith('3D!'))
    assert scene['followTf'] == 'map'
    parents, odometry_frames = {}, {}  # the bag's tf tree: child -> parent
    with AnyReader([run_folder / 'bag']) as reader:
        topics = {c.topic: c for c in reader.connections}
        energy = topics['/formation/energy']
        message = reader.deserialize(next(reader.messages([energy]))[2], energy.msgtype)
        wanted = [topics['/tf'], topics['/tf_static']] + [
            c for c in reader.connections if c.topic.endswith('/odom')]
        for connection, _, raw in reader.messages(wanted):
            decoded = reader.deserialize(raw, connection.msgtype)
            if connection.topic.endswith('/odom'):
                odometry_frames[connection.topic] = decoded.header.frame_id
                continue
            for transform in decoded.transforms:
                parents[transform.child_frame_id] = transform.header.frame_id

    def root(frame):
        while frame in parents:
            frame = parents[frame]
        return frame

    # REP-105: map -> <v>/odom (static) -> <v>/base_link (each vehicle's /tf)
    assert {frame: parents[frame] for frame in parents if frame.endswith('/base_link')} == {
        f'{v}/base_link': f'{v}/odom' for v in ('leader', 'f1', 'f2')}
    assert {parents[f'{v}/odom'] for v in ('leader', 'f1', 'f2')} == {'map'}
    for topic in scene['topics']:
        # the odometry of followers a 3-robot run does not have (the layout serves 5)
        assert topic in topics or re.fullmatch(r'/f[3-9]/odom', topic), topic
        if topic in odometry_frames:  # drawn in its frame, which the tree puts on the map
            assert root(odometry_frames[topic]) == scene['followTf'], topic
    for key in scene['transforms']:
        frame = key.removeprefix('frame:')
        assert frame == 'map' or frame in parents or re.fullmatch(r'f[3-9]/\w+', frame), key
    plotted = [path['value'] for key, config in panels.items() if key.startswith('Plot!')
               for path in config['paths']]
    assert plotted
    for path in plotted:
        topic, _, fields = path.partition('.')
        assert topic in topics, path
        value = message
        for field in fields.split('.'):
            name = field.removesuffix('[:]')
            value = getattr(value, name)
            if field.endswith('[:]'):
                assert len(value) == 3  # the wedge's three edges
                value = value[0]
        assert isinstance(value, float), path


def first_frame(run, gif):
    code, _, err = call_main(bag_main, 'cfc-bag', 'animate', run, '-o', gif, '--fps', '2',
                             '--speed', '1')
    assert code == 0, err
    with Image.open(gif) as movie:
        movie.seek(0)
        return np.asarray(movie.convert('RGB')).astype(int)


@pytest.mark.system
def test_animate_draws_the_obstacles_and_the_springs_through_a_formation_change(
        run_folder, tmp_path):
    # An obstacle in view at the start, and a change whose edges come and go.
    code, _, err = call_main(run_main, 'cfc-run', experiment_file(
        tmp_path, time_limit=4, obstacles=[{'x': 3.0, 'y': 6.0, 'radius': 1.0}],
        changes=[{'at': 1.0, 'formation': 'vee3', 'transition': 2.0}]), '--engine',
        'direct', '--no-progress')
    assert code == 0, err
    seen = first_frame(tmp_path / 'run', tmp_path / 'run.gif')
    # The same start without the obstacle (the module's run) gives the same view: what
    # differs is the disc, grey 0.35 at alpha 0.8 over white, about (122, 122, 122).
    plain = first_frame(run_folder, tmp_path / 'plain.gif')
    differs = np.any(np.abs(seen - plain) > 40, axis=-1)  # beyond the palettes' shifts
    grey = np.all(np.abs(seen - 122) < 20, axis=-1) & (np.ptp(seen, axis=-1) < 8)
    assert differs.sum() > 500  # a 1 m disc at about 30 pixels per metre
    assert (grey & differs).sum() > 0.8 * differs.sum()


def test_an_obstacle_is_drawn_only_while_its_set_is_in_force():
    from cfc_analysis.analysis import obstacles_in_force, RunData
    from cfc_analysis.animation import repulsion_range_of
    from cfc_core.formation import build_formation
    from cfc_core.obstacles import Obstacle
    a, b = Obstacle(1.0, 0.0, 1.0), Obstacle(5.0, 0.0, 1.0)
    data = RunData()
    # The monitor's set at 100 s (a real-time stamp), b handed out from 110 s, gone at 120.
    data.obstacle_sets = [(100.0, (a,)), (110.0, (a, b)), (120.0, (a,))]
    data.obstacles = (a, b)
    present = obstacles_in_force(data, np.array([99.0, 105.0, 110.0, 119.99, 120.0, 200.0]))
    assert present.tolist() == [[True, False], [True, False], [True, True], [True, True],
                                [True, False], [True, False]]
    document = {'leader': 'l', 'positions': {'l': [0, 0], 'f': [-5, 0]},
                'edges': [{'vehicles': ['f', 'l'], 'k': 1.0, 'c': 0.1}]}
    assert repulsion_range_of(build_formation(document)) == 2.0
    document['vehicle_repulsion'] = {'gain': 0.0}
    assert repulsion_range_of(build_formation(document)) == 0.0
