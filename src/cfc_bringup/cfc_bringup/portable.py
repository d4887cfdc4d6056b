"""
An experiment made self-contained: its ``config/`` tree as {relative path: text}.

A run on another machine (a Dask worker of `cfc_bringup.execution`) has none of the
files an experiment names there. `experiment_files` copies them into one tree::

    config/experiments/<name>.yaml     the experiment, naming only the files below
    config/formations/<name>.yaml      its formation (a sweep's constants put in)
    config/formations/<target>.yaml    each change's formation
    config/trajectories/<file>         its waypoints
    config/vehicle.yaml                its vehicle

with its obstacles written out in the experiment, and without ``output`` (the run's
folder is the caller's). ``scripts/cfc-run config/experiments/<name>.yaml`` runs it as
it is, wherever the tree is written (`write_files`).
"""

import os

from cfc_core.formation import build_formation
from cfc_core.obstacles import obstacles_document
from cfc_core.yaml_io import load_yaml
import yaml

from .experiment import load_experiment


def experiment_files(experiment_file, name, edit=None, base=None):
    """
    Return the ``config/`` tree of ``experiment_file`` as experiment ``name``.

    ``edit(document, formation)``, if given, changes the experiment's document and its
    formation's (plain mappings) in place before they are written; the formation is
    checked then (ValueError of one line). ``base`` is the file's `Experiment`, if the
    caller has loaded it already.
    """
    base = base or load_experiment(experiment_file)
    document = dict(load_yaml(experiment_file))
    formation = yaml.safe_load(yaml.safe_dump(base.formation_document))
    files = {}
    trajectory = f'trajectories/{os.path.basename(base.trajectory_file)}'
    with open(base.trajectory_file) as handle:
        files[f'config/{trajectory}'] = handle.read()
    with open(base.vehicle_file) as handle:
        files['config/vehicle.yaml'] = handle.read()
    changes = []
    for change in base.changes:
        target = f'formations/{os.path.basename(change.formation_file)}'
        files[f'config/{target}'] = change.text
        changes.append({'at': change.at, 'formation': target, 'transition': change.transition})
    document.update(name=name, formation=f'formations/{name}.yaml', trajectory=trajectory,
                    vehicle='vehicle.yaml', changes=changes,
                    obstacles=obstacles_document(base.timed_obstacles)['obstacles'])
    document.pop('output', None)
    if not changes:
        document.pop('changes')
    if edit is not None:
        edit(document, formation)
    build_formation(formation, source=f'formations/{name}.yaml')  # fails early, named
    files[f'config/formations/{name}.yaml'] = yaml.safe_dump(formation, sort_keys=False)
    files[f'config/experiments/{name}.yaml'] = yaml.safe_dump(document, sort_keys=False)
    return files


def write_files(files, top):
    """Write an `experiment_files` tree under ``top``; return the experiment file's path."""
    experiment = None
    for relative, text in files.items():
        target = os.path.join(top, relative)
        os.makedirs(os.path.dirname(target), exist_ok=True)
        with open(target, 'w') as handle:
            handle.write(text)
        if relative.startswith('config/experiments/'):
            experiment = target
    return experiment
