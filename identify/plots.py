"""Residual plots (paper Figs. 10 and 11), PNG; matplotlib is imported only here, on use.

- ``residual_histograms.png``: histograms of the x, y and z residuals after
  identification, with the normal density of their std (Fig. 10);
- ``residuals_per_configuration.png``: the x, y, z residuals of every point,
  per configuration, before and after (Fig. 11).
"""

import io
from pathlib import Path

import numpy as np

from model.errors import UserError

__all__ = ["render_plots", "write_plots", "require_matplotlib", "PLOT_FILES"]

HISTOGRAMS = "residual_histograms.png"
PER_CONFIGURATION = "residuals_per_configuration.png"
#: the files ``--plots DIR`` writes.
PLOT_FILES = (HISTOGRAMS, PER_CONFIGURATION)


def require_matplotlib():
    """Import matplotlib with a non-interactive backend, or raise :class:`UserError`."""
    try:
        import matplotlib
    except ImportError:
        raise UserError("--plots needs matplotlib, which is not installed: pip install robocal[plots]") \
            from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _png(fig, plt):
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def render_plots(result, measurements):
    """PNG bytes of the residual plots: dict file name -> bytes."""
    plt = require_matplotlib()
    after = result.residuals["after"].residuals
    before = result.residuals["before"].residuals
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for k, (ax, label) in enumerate(zip(axes, "xyz")):
        e = after[:, k]
        ax.hist(e, bins=max(10, min(60, int(np.sqrt(e.size)) + 1)), density=True, color="0.65",
                edgecolor="0.3")
        s = float(np.std(e))
        if s > 0:
            grid = np.linspace(e.min(), e.max(), 200)
            ax.plot(grid, np.exp(-0.5 * (grid - e.mean()) ** 2 / s**2) / (s * np.sqrt(2 * np.pi)), "k-")
        ax.set_title(f"{label}: mean {e.mean():+.3f}, std {s:.3f} mm")
        ax.set_xlabel(f"{label} residual after identification [mm]")
        ax.locator_params(axis="x", nbins=5)
    axes[0].set_ylabel("density")
    fig.tight_layout()
    histograms = _png(fig, plt)

    m = measurements
    fig, axes = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True)
    for ax, e, title in ((axes[0], before, "before (nominal robot, best-fit stations and tool)"),
                         (axes[1], after, "after identification")):
        for k, (label, marker) in enumerate(zip("xyz", "o^s")):
            ax.plot(m.config + 1, e[:, k], marker, ms=3, ls="none", label=label, alpha=0.8)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel("residual [mm]")
        ax.set_title(title)
        ax.legend(loc="upper right", ncol=3)
    axes[1].set_xlabel("configuration (order in the file)")
    axes[1].xaxis.get_major_locator().set_params(integer=True)
    fig.tight_layout()
    per_config = _png(fig, plt)
    return {HISTOGRAMS: histograms, PER_CONFIGURATION: per_config}


def write_plots(directory, pngs):
    """Write the PNGs into ``directory`` (created if missing), all whole or none, and no new directory
    left behind when a write fails."""
    from model.cli_support import write_files_atomic

    directory = Path(directory)
    paths = [directory / name for name in pngs]
    write_files_atomic(list(zip(paths, pngs.values())), directories=[directory])
    return paths
