"""Plot plumbing shared by the offline reports: a headless pyplot, and saving a figure with a
clear error naming the file."""

from __future__ import annotations

from auv_hil.errors import ConfigError


def pyplot():
    """matplotlib's pyplot on the non-interactive Agg backend (no display needed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save(fig, path: str) -> None:
    """Write ``fig`` to ``path`` (PNG at 90 dpi) and close it; ConfigError naming the file if it
    cannot be written."""
    import matplotlib.pyplot as plt
    try:
        fig.savefig(path, dpi=90)
    except OSError as exc:
        raise ConfigError(f"cannot write plot {path}: {exc}") from None
    finally:
        plt.close(fig)
