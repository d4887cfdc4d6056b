"""cfc_common.teardown: a teardown that hangs in native code, holding the GIL, is ended."""

import subprocess
import sys
import textwrap


def run(body):
    script = ('import time\nfrom cfc_common.teardown import bounded_teardown\n'
              + textwrap.dedent(body) + "print('after', flush=True)\n")
    return subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                          timeout=60)


def test_a_teardown_that_holds_the_gil_past_its_bound_ends_the_process_with_1():
    # A busy loop in C that never releases the GIL, as rmw_destroy_node's livelock does:
    # re.match of a catastrophic pattern, with no Python-level handler able to run.
    done = run("""
        import re
        with bounded_teardown(0.5):
            re.match(r'(a+)+$', 'a' * 40 + 'b')
    """)
    assert done.returncode == 1
    assert done.stdout == '' and done.stderr == ''  # the watchdog's report is discarded


def test_a_teardown_within_its_bound_leaves_the_process_to_go_on():
    done = run("""
        with bounded_teardown(5.0):
            time.sleep(0.1)
        time.sleep(6.0)  # past the bound: the watchdog was cancelled on leaving
    """)
    assert (done.returncode, done.stdout, done.stderr) == (0, 'after\n', '')
