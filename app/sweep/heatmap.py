"""Heat maps of one metric over two swept axes, and the tuner's Pareto plot.

matplotlib's object API with the Agg canvas (no pyplot, no GUI backend, no global state), so
the dashboard can render from a background thread."""
from __future__ import annotations

import math

import numpy as np


def _figure(size, dpi=100):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def grid_array(points: list[dict], xkey: str, ykey: str, column: str):
    """(xs, ys, Z) with Z[j, i] the ``column`` of the point at xs[i], ys[j] (nan where missing)."""
    xs = sorted({p[xkey] for p in points})
    ys = sorted({p[ykey] for p in points})
    Z = np.full((len(ys), len(xs)), math.nan)
    for p in points:
        v = p.get(column)
        Z[ys.index(p[ykey]), xs.index(p[xkey])] = math.nan if v is None else float(v)
    return xs, ys, Z


def draw_heatmap(ax, xs, ys, Z, xkey, ykey, label):
    """One annotated heat map with its colour bar on ``ax`` (diverged / missing cells grey, marked x)."""
    import matplotlib
    cmap = matplotlib.colormaps["viridis"].copy()
    cmap.set_bad("#bbbbbb")
    im = ax.imshow(np.ma.masked_invalid(Z), origin="lower", aspect="auto", cmap=cmap)
    cb = ax.figure.colorbar(im, ax=ax)
    cb.formatter.set_useOffset(False)
    cb.update_ticks()
    ax.set_xticks(range(len(xs)), [f"{x:.4g}" for x in xs], rotation=45)
    ax.set_yticks(range(len(ys)), [f"{y:.4g}" for y in ys])
    ax.set_xlabel(xkey)
    ax.set_ylabel(ykey)
    ax.set_title(label)
    for j in range(Z.shape[0]):
        for i in range(Z.shape[1]):
            z = Z[j, i]
            light = not np.isfinite(z) or im.norm(z) > 0.6  # viridis is light at its top
            ax.text(i, j, "x" if not np.isfinite(z) else f"{z:.4g}", ha="center", va="center", fontsize=7,
                    color="black" if light else "white")
    return im


def save_heatmap(path: str, points, xkey, ykey, column) -> None:
    """Write a PNG heat map of ``column`` (e.g. ``P1_mean``) over (xkey, ykey)."""
    xs, ys, Z = grid_array(points, xkey, ykey, column)
    fig = _figure((2.0 + 0.8 * len(xs), 1.6 + 0.5 * len(ys)))
    ax = fig.subplots()
    draw_heatmap(ax, xs, ys, Z, xkey, ykey, column)
    fig.tight_layout()
    fig.savefig(path)


def heatmap_rgb(xs, ys, Z, xkey, ykey, label, size=(4.8, 3.6)) -> np.ndarray:
    """The heat map as an (H, W, 3) uint8 image (for the dashboard)."""
    fig = _figure(size)
    ax = fig.subplots()
    draw_heatmap(ax, xs, ys, Z, xkey, ykey, label)
    fig.tight_layout()
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def save_pareto(path: str, trials: list[dict], front: list[dict], objectives) -> None:
    """Scatter of every finished trial over the first two objectives, the Pareto front joined."""
    fig = _figure((5.5, 4.2))
    ax = fig.subplots()
    a, b = objectives[0], objectives[1] if len(objectives) > 1 else objectives[0]
    ok = [t for t in trials if t.get(a) is not None and t.get(b) is not None]
    ax.scatter([t[a] for t in ok], [t[b] for t in ok], s=12, c="#999999", label="trials")
    fr = sorted(front, key=lambda t: t[a])
    ax.plot([t[a] for t in fr], [t[b] for t in fr], "o-", c="#d62728", label="Pareto front")
    for t in fr:
        ax.annotate(str(t["trial"]), (t[a], t[b]), fontsize=7)
    ax.set_xlabel(a)
    ax.set_ylabel(b)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)


__all__ = ["draw_heatmap", "grid_array", "heatmap_rgb", "save_heatmap", "save_pareto"]
