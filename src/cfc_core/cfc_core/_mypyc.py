"""
The decorator that keeps a class of a compiled module a plain Python class (mypyc).

The step's modules are compiled with mypyc (`setup.py`'s ``COMPILED``). A class in one is a
native class unless it says ``@mypyc_attr(native_class=False)``: the parameters' and
results' dataclasses do, so that they stay what they are in Python (fields not checked
against their annotations when made, methods that can be replaced). Without
mypy_extensions (a workspace built without it: nothing is compiled there) the decorator
does nothing.
"""

try:
    from mypy_extensions import mypyc_attr
except ImportError:  # pragma: no cover (nothing is compiled without it)
    def mypyc_attr(*attributes, **settings):  # type: ignore[misc]
        """Return the class as it is."""
        return lambda cls: cls

__all__ = ['mypyc_attr']
