"""Every notebook in notebooks/ runs top to bottom without errors, and each figure it shows holds
the data it is meant to: the expected number of curves, each with points, and the expected
number of scattered points or bars (an empty axes or a curve of no points fails).

The notebooks run with matplotlib's Agg backend and a recording ``plt.show``, which describes
every open figure (per axes: the finite points of each line, of each scatter and the bars)
before closing it; the description is read back from the kernel after the last cell.
"""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

import pliant

NOTEBOOKS = sorted((Path(__file__).resolve().parents[2] / "notebooks").glob("*.ipynb"))

# run first in the kernel: figures are described where they are shown
RECORDER = r'''
import json as _json
import matplotlib as _mpl
_mpl.use("agg", force=True)
import matplotlib.pyplot as _plt
import numpy as _np
from matplotlib.artist import Artist as _Artist
from matplotlib.collections import PathCollection as _PathCollection
from matplotlib.patches import Rectangle as _Rectangle

_recorded_figures = []

def _finite_points(xy):
    xy = _np.ma.filled(_np.ma.asarray(xy, dtype=float), _np.nan).reshape(-1, 2)
    return int(_np.isfinite(xy).all(axis=1).sum())

def _describe_axes(ax):
    lines = [_finite_points(l.get_xydata()) for l in ax.get_lines()]
    scatters = [_finite_points(c.get_offsets()) for c in ax.collections if isinstance(c, _PathCollection)]
    # a bar is a rectangle in data coordinates; an axvspan is drawn in the blended x-axis transform
    in_data = [_Artist.get_transform(p) == ax.transData for p in ax.patches]
    bars = sum(1 for p, d in zip(ax.patches, in_data)
               if d and isinstance(p, _Rectangle) and p.get_height() != 0 and _np.isfinite(p.get_height()))
    return {"title": ax.get_title(), "lines": lines, "scatters": scatters, "bars": bars,
            "spans": in_data.count(False)}

def _record_open_figures(shown):
    for n in _plt.get_fignums():
        fig = _plt.figure(n)
        _recorded_figures.append({"shown": shown, "axes": [_describe_axes(a) for a in fig.axes]})
    _plt.close("all")

def _recording_show(*args, **kwargs):
    _record_open_figures(True)

_plt.show = _recording_show
'''
REPORT = "_record_open_figures(False)\nprint(_json.dumps(_recorded_figures))"


def _bar_counts():
    bar = pliant.default_bar()
    layers = len({round(float(x), 9) for x in bar.rest_positions[:, 0]})
    return bar.num_nodes, layers


BAR_NODES, BAR_LAYERS = _bar_counts()
FRAME_NODES = pliant.mesh.default_frame().num_nodes
JOINTS = 14
# the shipped example objects' node counts, in the order the notebook draws them
EXAMPLE_NODES = [pliant.load_mesh(pliant.data.meshes_dir() / "objects" / f"{n}.msh").num_nodes
                 for n in ("u_part", "ring", "plate")]


def lines(*points):
    """An axes whose curves have these finite point counts (None: any number, at least 2)."""
    return {"lines": list(points)}


# per notebook, per figure shown, per axes: what must be drawn there. Scatter and bar counts are
# exact; a curve's point count is exact where the notebook fixes it, else at least 2.
EXPECTED = {
    "calibration.ipynb": [
        # rms residual per iteration; each of the 60 observations' residual before and after
        [lines(None), {"lines": [], "scatters": [60, 60]}],
    ],
    "closed_loop.ipynb": [
        # the real bar's and the model's target error per round; the model's E per round, the truth
        [lines(4, 4), lines(4, 2)],
    ],
    "custom_objective.ipynb": [
        [lines(None, None)],  # objective per iteration, L-BFGS and Gauss-Newton
        # start, two results, their centroid heights, the start's, the node target
        [{"lines": [2, 2, 2, 1], "scatters": [BAR_NODES] * 3}],
    ],
    "example_objects.ipynb": [
        # per object, in its plane then from the side: start, posed, gripped nodes, the target
        [{"lines": [], "scatters": [n, n, None, 1]} for n in EXAMPLE_NODES] * 2,
    ],
    "fig4_frame_targets.ipynb": [
        # before/after, top and front view: nodes, gripped nodes, the 4 targets, the 4 target nodes
        [{"lines": [], "scatters": [FRAME_NODES, None, 4, 4]}] * 4,
        [{"lines": [], "bars": 2 * JOINTS}],  # found and known joint changes
    ],
    "fig5_centerline.ipynb": [
        [lines(None, None, None)],  # error per iteration of the three optimizers
        # start and result: nodes, gripped nodes, the target curve (100 points), station centres
        [{"lines": [100, BAR_LAYERS], "scatters": [BAR_NODES, None]}] * 2,
    ],
    "fig7_session.ipynb": [
        [{"lines": [None], "spans": 5}],  # the error trace, one red span per scripted change
        [{"lines": [1], "scatters": [BAR_NODES, BAR_NODES]}],  # start, end, the last target
    ],
    "fig8_two_equilibria.ipynb": [
        [lines(11), lines(11)],  # softest mode and bow over 11 gripper steps
        [{"lines": [], "scatters": [BAR_NODES] * 3}],  # rest and two equilibria
    ],
    "sensitivity_speedup.ipynb": [
        [lines(JOINTS, JOINTS, JOINTS, JOINTS)],  # column differences, four mesh sizes
        [lines(4, 4), lines(4)],  # times and speed-up over the four sizes
    ],
    "statics_tour.ipynb": [
        [lines(BAR_LAYERS)],  # the sag at every station along the bar
    ],
    "sweep_material.ipynb": [
        # the study's summary plot: final error and one joint against E, all 8 tasks
        [{"lines": [], "scatters": [8]}, {"lines": [], "scatters": [8]}],
        [lines(4, 4), lines(4, 4)],  # the same per Poisson ratio, over the 4 values of E
    ],
}


def check_figures(name: str, figures: list[dict]) -> list[str]:
    """What differs between the figures a notebook showed and what EXPECTED says they show."""
    problems = []
    expected = EXPECTED[name]
    if [f["shown"] for f in figures] != [True] * len(figures):
        problems.append("a figure was made but never shown")
    if len(figures) != len(expected):
        return problems + [f"{len(figures)} figures shown, expected {len(expected)}"]
    for i, (fig, want_fig) in enumerate(zip(figures, expected)):
        if len(fig["axes"]) != len(want_fig):
            problems.append(f"figure {i}: {len(fig['axes'])} axes, expected {len(want_fig)}")
            continue
        for j, (ax, want) in enumerate(zip(fig["axes"], want_fig)):
            where = f"figure {i} axes {j} ({ax['title']!r})"
            if not (any(ax["lines"]) or any(ax["scatters"]) or ax["bars"]):
                problems.append(f"{where}: nothing is drawn")
            for kind in ("lines", "scatters"):
                got, exp = ax[kind], want.get(kind, [])
                if len(got) != len(exp):
                    problems.append(f"{where}: {len(got)} {kind}, expected {len(exp)}")
                    continue
                for k, (g, e) in enumerate(zip(got, exp)):
                    if (e is None and g < (2 if kind == "lines" else 1)) or (e is not None and g != e):
                        problems.append(f"{where}: {kind} {k} has {g} finite points, expected "
                                        f"{e if e is not None else 'at least 2' if kind == 'lines' else 'some'}")
            for kind in ("bars", "spans"):
                if ax[kind] != want.get(kind, 0):
                    problems.append(f"{where}: {ax[kind]} {kind}, expected {want.get(kind, 0)}")
    return problems


def test_every_notebook_has_figure_expectations():
    assert NOTEBOOKS
    assert sorted(p.name for p in NOTEBOOKS) == sorted(EXPECTED)


def test_check_figures_finds_empty_and_missing_data():
    """The statics tour's sag plot drawn from no nodes (as it once was) fails, and so do a
    missing curve and a scatter of the wrong node count."""
    good = [{"shown": True, "axes": [{"title": "sag", "lines": [BAR_LAYERS], "scatters": [], "bars": 0, "spans": 0}]}]
    assert check_figures("statics_tour.ipynb", good) == []
    empty = [{"shown": True, "axes": [{"title": "sag", "lines": [0], "scatters": [], "bars": 0, "spans": 0}]}]
    assert check_figures("statics_tour.ipynb", empty) == [
        "figure 0 axes 0 ('sag'): nothing is drawn",
        f"figure 0 axes 0 ('sag'): lines 0 has 0 finite points, expected {BAR_LAYERS}"]
    fig8 = [{"shown": True, "axes": [{"title": "", "lines": [11], "scatters": [], "bars": 0, "spans": 0},
                                     {"title": "", "lines": [], "scatters": [], "bars": 0, "spans": 0}]},
            {"shown": True, "axes": [{"title": "", "lines": [], "scatters": [BAR_NODES, 7, BAR_NODES], "bars": 0,
                                      "spans": 0}]}]
    assert check_figures("fig8_two_equilibria.ipynb", fig8) == [
        "figure 0 axes 1 (''): nothing is drawn", "figure 0 axes 1 (''): 0 lines, expected 1",
        f"figure 1 axes 0 (''): scatters 1 has 7 finite points, expected {BAR_NODES}"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs_and_draws_its_figures(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    nb.cells.insert(0, nbformat.v4.new_code_cell(RECORDER))
    nb.cells.append(nbformat.v4.new_code_cell(REPORT))
    client = NotebookClient(nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors
    report = "".join(o.get("text", "") for o in nb.cells[-1].outputs if o.output_type == "stream")
    figures = json.loads(report)
    assert check_figures(path.name, figures) == []
