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


#: the error curve's colour, and the shading of edits: a pale blue, clear of the orange curve
CURVE_COLOR = "#ff8c00"
EDIT_COLOR = "#c6d9f5"


def draw_error_trace(ax, times, errors_mm, changes=(), window: float = 60.0) -> None:
    """Draw the mean target error (mm) of the last ``window`` seconds into ``ax``, time counted
    back from the latest sample (0 = now), with the edits shaded. A single edit is a moment: its
    shading is widened to 1 % of the window on each side so that it reads as a band."""
    t = np.asarray(times, dtype=np.float64)
    e = np.asarray(errors_mm, dtype=np.float64)
    now = t[-1] if len(t) else 0.0
    half_width = 0.01 * window
    for a, b in edit_spans(changes):
        if b >= now - window - half_width:
            ax.axvspan(max(a - now - half_width, -window), min(b - now + half_width, 0.0), color=EDIT_COLOR, lw=0)
    keep = np.flatnonzero(t >= now - window)
    stride = max(1, len(keep) // 800)  # a few hundred points draw the same line
    keep = np.unique(np.r_[keep[::stride], keep[-1:]])
    if len(keep):
        ax.plot(t[keep] - now, e[keep], color=CURVE_COLOR, lw=1.6)
        ax.set_ylim(0.0, max(1.0, 1.1 * float(np.max(e[keep]))))
    else:
        ax.text(0.5, 0.5, "no target yet", ha="center", va="center", transform=ax.transAxes, color="#888")
        ax.set_ylim(0.0, 1.0)
    ax.set_xlim(-window, 0.0)
    ax.set_xlabel("seconds before now", fontsize=8)
    ax.set_ylabel("mean error (mm)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


def render_error_trace(times, errors_mm, changes=(), window: float = 60.0, size=(360, 180), dpi: int = 100) -> np.ndarray:
    """(h, w, 3) uint8 image of :func:`draw_error_trace` (``size`` = (w, h) pixels)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w, h = size
    fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    draw_error_trace(fig.add_axes((0.17, 0.23, 0.78, 0.7)), times, errors_mm, changes, window)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
