"""What a figure shows, read from its matplotlib objects: the checks that the figure tests and
the tests of the commands that write figures share."""

import numpy as np


def unlabelled(fig):
    """(title or index, which) of every axes missing a label; colour bars need one label."""
    missing = []
    for i, ax in enumerate(fig.axes):
        name = ax.get_title() or f"axes {i}"
        if not ax.has_data() and not ax.collections and not ax.images:
            continue  # an annotation-only panel
        if getattr(ax, "_colorbar", None) is not None or ax.get_label() == "<colorbar>":
            if not (ax.get_ylabel() or ax.get_xlabel()):
                missing.append((name, "colour bar"))
            continue
        for which, label in (("x", ax.get_xlabel()), ("y", ax.get_ylabel())):
            if not label.strip():
                missing.append((name, which))
    return missing


def line_data(fig):
    """(axes index, x, y) of every line drawn with data in ``fig``: (n,) float arrays."""
    out = []
    for i, ax in enumerate(fig.axes):
        for line in ax.lines:
            x = np.asarray(line.get_xdata(), float)
            y = np.asarray(line.get_ydata(), float)
            if x.size > 1:
                out.append((i, x, y))
    return out
