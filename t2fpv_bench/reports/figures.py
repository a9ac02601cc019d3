"""Figures as inline SVG text (matplotlib, Agg backend, deterministic output).

* :func:`ade_per_fold` — grouped bars: minADE per fold (and the average, when given) per
  method, with error bars for the spread over seeds where it is known;
* :func:`ladder_figure` — the ablation ladder: per fold, one bar per rung (each adding one FPV
  error), in one panel per metric (a PNG, :func:`to_png`);
* :func:`scene_figure` — the paper's Figure 3 style: one panel per method for one test scene,
  showing the raw detections, the imputed and corrected histories (when known), the
  ground-truth history and future (each agent in its own colour throughout), and the K
  predicted futures; at most :data:`PANELS_PER_ROW` panels a row.

Labels are plain text: a ``$`` is escaped so that matplotlib never reads a name as mathtext,
and matplotlib escapes what it writes into the SVG.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Colours of the methods (bars) and of the agents (trajectories).
#: Most scene panels side by side (more go to further rows).
PANELS_PER_ROW = 3
PALETTE = ("#1f5fa8", "#d9822b", "#2e8b57", "#a8321f", "#6a4c93", "#00838f", "#8d6e63",
           "#c2185b", "#558b2f", "#5d6d7e")


def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    matplotlib.rcParams.update({"svg.hashsalt": "t2fpv-bench", "svg.fonttype": "path",
                                "font.size": 9, "axes.spines.top": False,
                                "axes.spines.right": False, "text.usetex": False})
    return plt


def plain(text: str) -> str:
    """``text`` safe as a matplotlib label (no mathtext)."""
    return str(text).replace("$", r"\$")


def to_svg(fig: Any) -> str:
    """The figure as an ``<svg>`` element (no XML prolog), then closed."""
    plt = pyplot()
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None}, bbox_inches="tight")
    plt.close(fig)
    text = buf.getvalue()
    return text[text.index("<svg"):]


def ade_per_fold(methods: Sequence[tuple[str, dict[str, tuple[float, float | None]]]],
                 folds: Sequence[str], title: str = "minADE per fold") -> str:
    """Grouped bar chart: for every fold of ``folds`` (which may end with an ``Avg`` group),
    one bar per method (``(label, {fold: (mean, std or None)})``), error bars where a std is
    known."""
    plt = pyplot()
    n = max(len(methods), 1)
    width = 0.8 / n
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * len(folds) + 0.25 * n * len(folds)), 3.4))
    x = np.arange(len(folds))
    for i, (label, values) in enumerate(methods):
        means = [values.get(f, (np.nan, None))[0] for f in folds]
        stds = [values.get(f, (np.nan, None))[1] for f in folds]
        errs = [s or 0.0 for s in stds] if any(s is not None for s in stds) else None
        ax.bar(x - 0.4 + width * (i + 0.5), means, width * 0.92, yerr=errs, capsize=2,
               color=PALETTE[i % len(PALETTE)], label=plain(label))
    ax.set_xticks(x, [plain(f) for f in folds])
    ax.set_ylabel("minADE (m)")
    ax.set_title(plain(title))
    ax.grid(axis="y", color="#e3e6ea", linewidth=0.6)
    ax.set_axisbelow(True)
    ax.legend(fontsize=7, frameon=False, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return to_svg(fig)


def ladder_figure(panels: Sequence[tuple[str, dict[str, dict[str, float | None]]]],
                  rungs: Sequence[str], folds: Sequence[str], title: str) -> Any:
    """The ablation ladder as a matplotlib figure: one panel (a row) per ``(y label, {rung:
    {fold: value or None}})``, in each a group of bars per fold with one bar per rung (ladder order,
    light to dark), the value written over each bar.  Close it with :func:`to_png`."""
    plt = pyplot()
    n = max(len(rungs), 1)
    width = 0.8 / n
    fig, axes = plt.subplots(len(panels), 1, squeeze=False, sharex=True,
                             figsize=(max(5.0, 0.3 * n * len(folds) + 1.5), 2.8 * len(panels)))
    shades = plt.get_cmap("viridis")(np.linspace(0.9, 0.15, n))
    x = np.arange(len(folds))
    for ax, (label, values) in zip(axes[:, 0], panels, strict=True):
        for i, rung in enumerate(rungs):
            ys = [values.get(rung, {}).get(f) for f in folds]
            ys = [np.nan if v is None else float(v) for v in ys]
            bars = ax.bar(x - 0.4 + width * (i + 0.5), ys, width * 0.92, color=shades[i],
                          label=plain(rung))
            for b, v in zip(bars, ys, strict=True):
                if np.isfinite(v):
                    ax.annotate(f"{v:.2f}", (b.get_x() + b.get_width() / 2, v), fontsize=5.5,
                                ha="center", va="bottom", xytext=(0, 1),
                                textcoords="offset points")
        ax.set_xticks(x, [plain(f) for f in folds])
        ax.set_ylabel(plain(label))
        ax.grid(axis="y", color="#e3e6ea", linewidth=0.6)
        ax.set_axisbelow(True)
    axes[0][0].legend(fontsize=7, frameon=False, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.suptitle(plain(title), fontsize=9)
    return fig


def to_png(fig: Any, dpi: int = 130) -> bytes:
    """The figure as PNG bytes (no timestamp or software metadata), then closed."""
    plt = pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None}, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


@dataclass(frozen=True)
class ScenePanel:
    """One method's view of a scene: arrays over the scene's rows [R] (ego first).

    ``obs`` [R, 8, 2] with NaN where the tracker gave no point; ``imputed`` and ``corrected``
    [R, 8, 2] or None when the run did not record them; ``gt_hist`` [R, 8, 2], ``gt_fut``
    [R, 12, 2]; ``pred`` [R, K, 12, 2]; ``ade`` [R] the per-agent minADE."""

    label: str
    obs: np.ndarray
    imputed: np.ndarray | None
    corrected: np.ndarray | None
    gt_hist: np.ndarray
    gt_fut: np.ndarray
    pred: np.ndarray
    ade: np.ndarray


def scene_figure(panels: Sequence[ScenePanel], title: str) -> str:
    """One panel per method, the same axes limits in all of them."""
    plt = pyplot()
    n = len(panels)
    cols = min(n, PANELS_PER_ROW)
    nrows = -(-n // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 4.6 * nrows), squeeze=False,
                             gridspec_kw={"hspace": 0.45})
    for ax in axes.ravel()[n:]:
        ax.set_axis_off()
    (x0, x1), (y0, y1) = _limits(panels)
    for ax, p in zip(axes.ravel(), panels, strict=False):
        for r in range(p.gt_hist.shape[0]):
            c = PALETTE[r % len(PALETTE)]
            for k in range(p.pred.shape[1]):
                ax.plot(*_anchored(p, r, p.pred[r, k]).T, color=c, alpha=0.3, linewidth=0.7)
            ax.plot(*p.gt_hist[r].T, color=c, linewidth=3.0, alpha=0.4)
            ax.plot(*np.concatenate([p.gt_hist[r, -1:], p.gt_fut[r]]).T, color=c,
                    linewidth=3.0, alpha=0.4, linestyle=(0, (3, 2)))
            if p.imputed is not None:
                ax.plot(*p.imputed[r].T, color=c, linewidth=1.2, linestyle=(0, (1, 1.5)))
            if p.corrected is not None:
                ax.plot(*p.corrected[r].T, color=c, linewidth=1.6)
            ax.scatter(*p.obs[r].T, s=14, color=c, marker="x" if r else "o", zorder=3,
                       linewidths=1.0)
        ax.set_title(plain(f"{p.label}\nscene minADE {np.mean(p.ade):.2f} m"), fontsize=8)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box")
        ax.grid(color="#eceff2", linewidth=0.5)
        ax.set_xlabel("x (m)")
    for row in axes:
        row[0].set_ylabel("y (m)")
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="#777", lw=3.0, alpha=0.4, label="GT history"),
               Line2D([], [], color="#777", lw=3.0, alpha=0.4, ls=(0, (3, 2)),
                      label="GT future"),
               Line2D([], [], color="#777", marker="x", lw=0, label="raw detections (o: ego)"),
               Line2D([], [], color="#777", lw=1.2, ls=(0, (1, 1.5)), label="imputed history"),
               Line2D([], [], color="#777", lw=1.6, label="corrected history"),
               Line2D([], [], color="#777", lw=0.7, alpha=0.5, label="K predictions")]
    fig.legend(handles=handles, loc="lower center", ncol=3 if cols < 3 else 6, frameon=False,
               fontsize=7, bbox_to_anchor=(0.5, -0.04 / nrows))
    fig.suptitle(plain(title), fontsize=9)
    return to_svg(fig)


def _limits(panels: Sequence[ScenePanel]) -> tuple[tuple[float, float], tuple[float, float]]:
    """Square limits around every point of every panel (the same in all panels)."""
    pts = np.concatenate([np.concatenate([p.gt_hist.reshape(-1, 2), p.gt_fut.reshape(-1, 2),
                                          p.pred.reshape(-1, 2)]) for p in panels])
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2 * 1.08, 1.0)
    return (mid[0] - half, mid[0] + half), (mid[1] - half, mid[1] + half)


def _anchored(p: ScenePanel, r: int, fut: np.ndarray) -> np.ndarray:
    """A predicted future drawn from the history point it continues (the last point the
    predictor saw: corrected, else imputed, else the GT history's last point)."""
    last = next(h for h in (p.corrected, p.imputed, p.gt_hist) if h is not None)[r, -1:]
    return np.concatenate([last, fut])
