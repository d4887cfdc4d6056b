"""
Where the project's folders are: the one that holds ``config/`` and receives ``runs/``.

The tools are an installed package, so they cannot find the repository from their own
file. The scripts under ``scripts/`` export ``CFC_HOME`` (the repository); without it
the current folder is taken.
"""

import os


def project_root():
    """Return the project folder: ``$CFC_HOME``, else the current folder."""
    return os.path.abspath(os.environ.get('CFC_HOME') or os.getcwd())


def config_dir():
    """Return the project's ``config/`` folder."""
    return os.path.join(project_root(), 'config')
