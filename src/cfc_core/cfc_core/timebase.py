"""
The cores' time: integer nanoseconds, as message stamps and the lockstep clock count it.

Steps never drift by rounding in integers; a law that needs seconds converts with
`seconds`, which gives exactly what ``stamp.sec + stamp.nanosec * 1e-9`` gives for the
same instant, so the nodes and the direct engine compute with the same floats.
"""

NS_PER_S = 1_000_000_000


def seconds(t_ns):
    """Return integer nanoseconds as float seconds, as ``sec + nanosec * 1e-9``."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return sec + nanosec * 1e-9
