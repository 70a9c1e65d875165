"""The Agg `plt` and `save` every figure of camnet uses (import them inside
the function that draws, so start-up does not pay for matplotlib)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def save(fig: Any, out: Path) -> Path:
    """Write a figure as PNG and free it."""
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def top_view(ax: Any, title: str, unit: str | None = "m") -> None:
    """An axes seen from above: equal scales, x and y labelled (in `unit`,
    or bare when None), a light grid, the legend and the title."""
    ax.set_aspect("equal")
    ax.set_xlabel("x" if unit is None else f"x [{unit}]")
    ax.set_ylabel("y" if unit is None else f"y [{unit}]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
