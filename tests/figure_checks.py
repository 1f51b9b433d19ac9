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


def unexplained(fig):
    """(title or index, label) of every line drawn with data, and every contour, that its axes'
    legend does not name, by its label or by an entry of the same kind (line style, width and
    marker; the colour may be a method's): a reader cannot tell what it is."""
    from matplotlib.contour import ContourSet
    from matplotlib.lines import Line2D

    def kind(line):
        return line.get_linestyle(), round(float(line.get_linewidth()), 2), line.get_marker()

    missing = []
    for i, ax in enumerate(fig.axes):
        name = ax.get_title() or f"axes {i}"
        legend = ax.get_legend()
        named = {t.get_text() for t in legend.get_texts()} if legend else set()
        kinds = {kind(h) for h in (legend.legend_handles if legend else [])
                 if isinstance(h, Line2D)}
        for line in ax.lines:
            if len(line.get_xdata()) and line.get_label() not in named and kind(
                    line) not in kinds:
                missing.append((name, line.get_label()))
        if any(isinstance(c, ContourSet) for c in ax.collections) and not any(
                "boundary" in n for n in named):
            missing.append((name, "contour"))
    return missing
