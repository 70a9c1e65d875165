"""The Agg `plt` and `save` every figure of camnet uses (import them inside
the function that draws, so start-up does not pay for matplotlib), and
`unlabelled`, what a figure lacks for a reader."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.category import StrCategoryFormatter  # noqa: E402
from matplotlib.ticker import FixedFormatter, FixedLocator, FuncFormatter  # noqa: E402

UNIT = re.compile(r"\[[^\]]+\]")  # a unit in square brackets: "world time [s]", "beta [%]", "NEES [dimensionless]"


def save(fig: Any, out: Path) -> Path:
    """Write a figure as PNG and free it."""
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def top_view(ax: Any, title: str, unit: str = "m") -> None:
    """An axes seen from above: equal scales, x and y labelled in `unit`, a
    light grid, the legend and the title."""
    ax.set_aspect("equal")
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)


def _named_ticks(axis: Any) -> bool:
    """The ticks name categories (robots, arms), so the axis has no unit:
    strings plotted, or `set_ticks(ticks, labels)` (which matplotlib makes
    a FuncFormatter over a FixedLocator, or a FixedFormatter)."""
    formatter = axis.get_major_formatter()
    return isinstance(formatter, (FixedFormatter, StrCategoryFormatter)) or (
        isinstance(formatter, FuncFormatter) and isinstance(axis.get_major_locator(), FixedLocator))


def _label_problem(ax: Any, which: str) -> str | None:
    """What the x or y label of `ax` itself lacks: text, and in it a unit in
    brackets unless the ticks name categories."""
    label = ax.get_xlabel() if which == "x" else ax.get_ylabel()
    if not label.strip():
        return f"no {which} label"
    if UNIT.search(label) or _named_ticks(ax.xaxis if which == "x" else ax.yaxis):
        return None
    return f"{which} label {label!r} has no [unit]"


def _axis_problem(ax: Any, which: str) -> str | None:
    """`_label_problem`, where an axis shared with another axes is labelled
    once (the top panel of a column takes the bottom one's x label)."""
    problem = _label_problem(ax, which)
    if problem == f"no {which} label":
        shared = ax.get_shared_x_axes() if which == "x" else ax.get_shared_y_axes()
        if any(_label_problem(o, which) is None for o in shared.get_siblings(ax) if o is not ax):
            return None
    return problem


def unlabelled(fig: Any) -> list[str]:
    """What `fig` lacks for a reader, one line per gap ([] if nothing): on
    every axes an x and a y label, each with a unit in brackets (see
    `_axis_problem`); a title (its own, or the figure's suptitle); a legend
    where more than one labelled artist is drawn (or a figure legend); on a
    colourbar, a label with a unit."""
    missing = []
    suptitle = fig.get_suptitle().strip()
    for k, ax in enumerate(fig.axes):
        name = f"axes {k} ({ax.get_title() or suptitle or 'untitled'})"
        if getattr(ax, "_colorbar", None) is not None:
            label = ax.get_ylabel() or ax.get_xlabel()
            if not UNIT.search(label):
                missing.append(f"{name}: colourbar label {label!r} has no [unit]")
            continue
        missing += [f"{name}: {p}" for p in (_axis_problem(ax, "x"), _axis_problem(ax, "y")) if p]
        if not (ax.get_title().strip() or ax.get_title(loc="left").strip() or suptitle):
            missing.append(f"{name}: no title")
        _, labels = ax.get_legend_handles_labels()
        if len(labels) > 1 and ax.get_legend() is None and not fig.legends:
            missing.append(f"{name}: {len(labels)} labelled series ({', '.join(labels[:3])}, ...) and no legend")
    return missing
