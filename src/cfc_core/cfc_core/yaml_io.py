"""
Reading the project's YAML files with errors a user can act on.

Every configuration file of cfc (vehicle parameters, formations, waypoints, experiments)
is read through `load_yaml`: a missing file, malformed YAML or a key given twice in one
mapping is a ValueError of one line that starts with the file's path. `check_keys` refuses
unknown keys with a "did you mean" hint, so a typo never passes silently.
"""

import difflib

import yaml


class _StrictLoader(yaml.SafeLoader):
    """A SafeLoader that refuses a key given twice in one mapping."""


def _construct_mapping(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f'duplicate key {key!r}', key_node.start_mark)
        seen.add(key)
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                              _construct_mapping)


def load_yaml(path):
    """
    Return the document of a YAML file.

    Raises
    ------
    ValueError
        ``<path>: ...`` on an unreadable file, malformed YAML or a duplicate key.

    """
    try:
        with open(path) as handle:
            return yaml.load(handle, Loader=_StrictLoader)  # noqa: S506 (a SafeLoader)
    except OSError as error:
        raise ValueError(f'{path}: cannot read: {error.strerror}') from None
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' (line {mark.line + 1})' if mark else ''
        problem = getattr(error, 'problem', None) or 'malformed YAML'
        if problem.startswith('duplicate key'):
            raise ValueError(f'{path}: {problem}{where}') from None
        raise ValueError(f'{path}: malformed YAML{where}: {problem}') from None


def check_keys(mapping, allowed, where):
    """
    Refuse keys of ``mapping`` that are not in ``allowed``.

    Raises
    ------
    ValueError
        ``<where>: unknown key 'x' (did you mean 'y'?)``; ``where`` names the file and
        the place in it.

    """
    if not isinstance(mapping, dict):
        raise ValueError(f'{where}: expected a mapping, not {type(mapping).__name__}')
    for key in mapping:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), list(allowed), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else \
                f' (allowed: {", ".join(sorted(allowed))})'
            raise ValueError(f'{where}: unknown key {key!r}{hint}')
