"""Progress lines for long work (sweeps, tuning, reproduce) on a terminal or in a log.

The studies report progress as one line of text per event through a ``progress`` callable;
:func:`printer` is the callable the command line and the sweep scripts pass.
"""

from __future__ import annotations

import sys

__all__ = ["printer"]


def printer(stream=None):
    """A ``progress`` callable writing to ``stream`` (default ``sys.stderr``).

    On a terminal a bar line (one starting with ``'['``) overwrites the previous bar in place;
    in a log or a pipe every line is printed on its own (one per chunk or update, no ``\\r``).
    """
    state = {"bar": False}

    def show(line: str) -> None:
        out = stream or sys.stderr
        tty = getattr(out, "isatty", lambda: False)()
        if tty and line.startswith("["):
            out.write("\r" + line)
            state["bar"] = True
        else:
            out.write(("\n" if state["bar"] else "") + line + "\n")
            state["bar"] = False
        out.flush()

    def close() -> None:
        """End an open bar line (call once when the work is done)."""
        if state["bar"]:
            (stream or sys.stderr).write("\n")
            state["bar"] = False

    show.close = close
    return show
