"""The process that draws a run's figures while its metrics are computed (FigureDrawer)."""

import subprocess
import sys

import pytest

# Run in a process of its own: the pytest worker has threads, beside which no drawer is
# forked (the last case checks that).
PROGRAM = """
import os, signal, sys, threading, time
from cfc_analysis.analysis import read_run
from cfc_analysis.plots import plot_run
from cfc_bringup.figure_drawer import FigureDrawer
bag, top = sys.argv[1], sys.argv[2]
data = read_run(bag)

# drawn by the drawer: the same files plot_run draws here
drawer = FigureDrawer()
assert drawer.pid and drawer.draw(data, os.path.join(top, 'drawn'), 'a run')
assert drawer.wait() is None
drawer.close()
plot_run(data, os.path.join(top, 'here'), 'a run')
def files(name):
    folder = os.path.join(top, name)
    return {file: open(os.path.join(folder, file), 'rb').read() for file in os.listdir(folder)}
drawn = files('drawn')
assert len(drawn) == 3 and drawn == files('here'), sorted(drawn)

# what plot_run raises, in one line
drawer = FigureDrawer()
assert drawer.draw(None, os.path.join(top, 'none'), 'nothing')
failed = drawer.wait()
assert isinstance(failed, str) and failed.startswith('AttributeError: '), failed
assert '\\n' not in failed, failed

# killed before the run ends: not handed over (the run draws them itself)
drawer = FigureDrawer()
os.kill(drawer.pid, signal.SIGKILL)
time.sleep(0.5)
assert drawer.draw(data, os.path.join(top, 'killed'), 'a run') is False
drawer.close()

# killed while it draws: no word from it (False: the run draws them)
drawer = FigureDrawer()
assert drawer.draw(data, os.path.join(top, 'cut'), 'a run')
os.kill(drawer.pid, signal.SIGKILL)
assert drawer.wait() is False

# sent away with nothing: it ends, reaped
drawer = FigureDrawer()
pid = drawer.pid
drawer.close()
try:
    os.kill(pid, 0)
    raise AssertionError('the drawer is still there')
except ProcessLookupError:
    pass

# beside another thread: no fork
stop = threading.Event()
thread = threading.Thread(target=stop.wait)
thread.start()
assert FigureDrawer().pid is None and FigureDrawer().draw(data, top, 'x') is False
stop.set()
thread.join()
print('done')
"""


@pytest.mark.system  # the reference run
def test_the_drawer_draws_what_plot_run_draws_and_says_why_not(reference, tmp_path):
    _, run = reference
    result = subprocess.run([sys.executable, '-c', PROGRAM, str(run / 'bag'), str(tmp_path)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and result.stdout.strip() == 'done', \
        result.stdout[-2000:] + result.stderr[-3000:]
