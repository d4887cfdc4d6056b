"""
The layers of docs/ARCHITECTURE.md, checked on the installed packages (import-linter).

``lint-imports`` reads ``.importlinter``: each package imports only the layers below it,
the laws, the bag and the analysis load no rclpy, and the direct engine's run imports
nothing of the orchestrator or the nodes, nor rclpy. A tree that breaks a layer is refused too, so
the check is known to fail when it should.
"""

import os
import subprocess
import sys

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LINT = os.path.join(os.path.dirname(sys.executable), 'lint-imports')


def lint(config, cwd, path=None):
    env = dict(os.environ, COLUMNS='200')  # rich: no wrapped lines
    if path:
        env['PYTHONPATH'] = path
    return subprocess.run([LINT, config, '--no-cache'], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_every_layer_imports_only_the_layers_below_it():
    done = lint(os.path.join(TOP, '.importlinter'), TOP)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert 'Contracts: 4 kept, 0 broken.' in done.stdout


def test_a_direct_run_from_its_command_line_loads_no_rclpy():
    # At run time too: cfc-run's main and the direct engine, imported as `cfc-run
    # --engine direct` imports them (the orchestrator only if the engine is ros).
    code = ('import sys, cfc_bringup.run_main, cfc_bringup.direct; '
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'rclpy'}))")
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=120)
    assert (done.returncode, done.stdout) == (0, '[]\n'), done.stderr[-2000:]


def test_a_lower_layer_that_imports_a_higher_one_is_refused(tmp_path):
    for package, body in (('high', 'import low\n'), ('low', 'from high import thing\n')):
        (tmp_path / package).mkdir()
        (tmp_path / package / '__init__.py').write_text(body + 'thing = 1\n')
    (tmp_path / 'layers.ini').write_text(
        '[importlinter]\nroot_packages =\n    high\n    low\n\n'
        '[importlinter:contract:layers]\nname = layers\ntype = layers\n'
        'layers =\n    high\n    low\n')
    done = lint(str(tmp_path / 'layers.ini'), tmp_path, path=str(tmp_path))
    assert done.returncode == 1, done.stdout
    assert 'low -> high' in done.stdout and 'Contracts: 0 kept, 1 broken.' in done.stdout
