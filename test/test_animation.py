"""
scripts/cfc-bag animate: a recorded run as a GIF, from its bag alone.

A real run (the 3-robot wedge for 4 s on the direct engine, through cfc-run) is
animated through the command a user runs; the frames are counted and looked at.
"""

import os
import subprocess

from cfc_bringup.analysis import read_run
from cfc_bringup.animation import frame_times
import numpy as np
from PIL import Image

from test_bag import write_sample_bag
from test_system import experiment_file, RUN

BAG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'scripts',
                   'cfc-bag')


def test_animate_renders_every_frame_of_a_run(tmp_path):
    done = subprocess.run([*RUN, experiment_file(tmp_path, time_limit=4), '--engine',
                           'direct', '--no-progress'], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    gif = tmp_path / 'run.gif'
    done = subprocess.run([BAG, 'animate', str(tmp_path / 'run'), '-o', str(gif),
                           '--fps', '5', '--speed', '1'], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert 'animate: ' in done.stderr  # the progress, a line per tenth off a terminal
    data = read_run(str(tmp_path / 'run' / 'bag'))
    frames = frame_times(data, 5.0, 1.0)
    with Image.open(gif) as movie:
        assert movie.n_frames == frames.size  # one frame per 0.2 s of the 4 s run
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
        done = subprocess.run([BAG, 'animate', str(tmp_path / 'bag'), *extra],
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 2
        assert message in done.stderr and 'Traceback' not in done.stderr
        assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / 'animation.gif').exists()
