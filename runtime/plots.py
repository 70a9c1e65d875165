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
