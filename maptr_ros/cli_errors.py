"""One error and exit-code convention for every command-line tool of the package.

Exit codes:

* ``0``: done;
* ``1``: refused: a bad or missing input file, bad data, a failed run (one line on stderr,
  ``<tool>: <what>``, naming the file and the problem; never a traceback);
* ``2``: bad usage (argparse's own convention for unknown flags or bad values);
* ``130``: interrupted (Ctrl-C).

A tool's ``main`` is wrapped with :func:`cli_main`; it raises :class:`ToolError` (or one of the
expected error types in :data:`EXPECTED_ERRORS`) for anything it refuses. ``MAPTR_TRACEBACK=1`` in
the environment re-raises them (for debugging).
"""

from __future__ import annotations

import functools
import os
import sys

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class ToolError(Exception):
    """A refusal with a message for the user (the file and the problem)."""


EXPECTED_ERRORS: tuple[type[BaseException], ...] = (ToolError, ValueError, OSError, LookupError, RuntimeError)
"""Errors a tool reports in one line (bag, model file, data and I/O errors all derive from these)."""


def report(prog: str, exc: BaseException) -> None:
    """Print ``<prog>: <message>`` (the first line that says something) on stderr."""
    text = str(exc).strip() or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in text:
        text = f"{exc.filename}: {text}"
    print(f"{prog}: {text}", file=sys.stderr, flush=True)


def cli_main(prog: str):
    """Decorator for ``main(argv=None) -> int``: expected errors -> one line + exit 1, Ctrl-C -> 130."""

    def wrap(main):
        @functools.wraps(main)
        def run(argv=None) -> int:
            try:
                code = main(argv)
            except KeyboardInterrupt:
                print(f"{prog}: interrupted", file=sys.stderr, flush=True)
                return EXIT_INTERRUPTED
            except EXPECTED_ERRORS as exc:
                if os.environ.get("MAPTR_TRACEBACK"):  # developers: the whole story
                    raise
                report(prog, exc)
                return EXIT_REFUSED
            return EXIT_OK if code is None else int(code)

        return run

    return wrap
