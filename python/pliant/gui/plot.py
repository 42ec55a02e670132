"""The GUI's live error plot, drawn with matplotlib into an image for the panel (the paper's
Fig. 7 look: error over time, with the moments the user was editing targets shaded)."""

from __future__ import annotations

import numpy as np


def edit_spans(changes, gap: float = 0.3) -> list[tuple[float, float]]:
    """Merge the times of single edits (s) into spans of continuous editing (a drag)."""
    spans: list[list[float]] = []
    for t in changes:
        if spans and t - spans[-1][1] <= gap:
            spans[-1][1] = t
        else:
            spans.append([t, t])
    return [(a, b) for a, b in spans]


def render_error_trace(times, errors_mm, changes=(), window: float = 60.0, size=(360, 220), dpi: int = 100) -> np.ndarray:
    """(h, w, 3) uint8 image of the mean target error (mm) over the last ``window`` seconds."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w, h = size
    fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.17, 0.2, 0.78, 0.7))
    t = np.asarray(times, dtype=np.float64)
    e = np.asarray(errors_mm, dtype=np.float64)
    t1 = t[-1] if len(t) else 0.0
    t0 = max(0.0, t1 - window)
    for a, b in edit_spans(changes):
        if b >= t0:
            ax.axvspan(max(a, t0), max(b, a + 0.05), color="#ffd9a8", lw=0)
    keep = np.flatnonzero(t >= t0)
    stride = max(1, len(keep) // 800)  # a few hundred points draw the same line
    keep = np.unique(np.r_[keep[::stride], keep[-1:]])
    if len(keep):
        ax.plot(t[keep], e[keep], color="#ff8c00", lw=1.6)
        ax.set_ylim(0.0, max(1.0, 1.1 * float(np.max(e[keep]))))
        ax.set_xlim(t0, max(t1, t0 + 1.0))
    else:
        ax.text(0.5, 0.5, "no target yet", ha="center", va="center", transform=ax.transAxes, color="#888")
        ax.set_ylim(0.0, 1.0)
    ax.set_xlabel("time (s)", fontsize=8)
    ax.set_ylabel("mean error (mm)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
