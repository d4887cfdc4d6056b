"""Call a command-line tool's ``main()`` in this process, as its script would."""

import contextlib
import io
import sys


def call_main(main, prog, *arguments):
    """
    Run ``main()`` with ``sys.argv = [prog, *arguments]``; return (exit code, stdout, stderr).

    The exit code is what the script would exit with: ``main()``'s return value, or the
    code of a ``SystemExit`` it raised (argparse's refusals, ``--help``). Tools refuse bad
    input before they start anything, so a refusal is checked here in milliseconds instead
    of through a new interpreter; one subprocess test per script covers the wrapper.
    """
    out, err = io.StringIO(), io.StringIO()
    saved = sys.argv
    sys.argv = [prog, *map(str, arguments)]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main()
            except SystemExit as stop:
                code = stop.code
    finally:
        sys.argv = saved
    if code is None:
        code = 0
    elif not isinstance(code, int):  # sys.exit('message') prints it and exits 1
        print(code, file=err)
        code = 1
    return code, out.getvalue(), err.getvalue()
