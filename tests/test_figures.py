"""Every figure the demo and a thesis run write, checked through matplotlib's objects (not pixels).

Small real inputs: short runs of the thesis's problem files (Chapters 2-4),
the Chapter 5 special formation, a small mapping comparison and a quick
bench.  Each figure must have labelled axes (maps: equal aspect, axes in
units), a title or panel label, a legend outside every data area where the
issue complained of legends over the data, log scales where convergence or
gaps are shown, agent numbers that cover no marker, and the saved files the
sizes the style promises (PNG at 200 dpi, GIF 720 pixels wide).
"""

from __future__ import annotations

import itertools
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from optformation.plotting import plt, save
from optformation.plotting import bench as pb
from optformation.plotting import event_triggered as pe
from optformation.plotting import formation as pf
from optformation.plotting import geometry as pg
from optformation.plotting import mapping as pm
from optformation.plotting import reconfiguration as pr
from optformation.plotting import style
from optformation.problem import load_problem

ROOT = Path(__file__).resolve().parent.parent
THESIS = ROOT / "problems" / "thesis"


def _simulate(name: str, *overrides: str):
    try:
        from optformation.runs.formation import simulate_problem
    except ImportError:  # before the move of the drivers
        from optformation.simulation import simulate_problem
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return simulate_problem(load_problem(THESIS / f"{name}.toml", overrides=list(overrides)))


@pytest.fixture(scope="module")
def ch2():
    """Chapter 2, Example 1 (five ellipses, fixed mapping), 30 steps."""
    return _simulate("ch2-example1", "stop.max_steps=30", 'method.distance="fast"')


@pytest.fixture(scope="module")
def ch2_random():
    """Chapter 2, Example 3 (ten ellipses, random mapping, eta = 10), 30 steps: the mapping changes early."""
    return _simulate("ch2-example3", "stop.max_steps=30", 'method.distance="fast"')


@pytest.fixture(scope="module")
def ch4():
    """Chapter 4, Example 2, 60 steps, with its time-triggered baseline."""
    try:
        from optformation.runs.event_triggered import run_variant
    except ImportError:  # before the move of the drivers
        from optformation.control.event_triggered import run_variant

    pb_ = load_problem(THESIS / "ch4-example2.toml", overrides=["stop.max_steps=60"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pb_, run_variant(pb_, "thesis", progress=False), run_variant(pb_, "time-triggered", progress=False)


@pytest.fixture(scope="module")
def ch5():
    """Chapter 5, Example 3, agents located in F^2: the thesis's heuristic and the NLP."""
    from optformation.reconfiguration import special_formation

    prob = load_problem(THESIS / "ch5-example3-F2.toml")
    out = {}
    for method in ("thesis", "nlp"):
        p = prob if method == "thesis" else load_problem(THESIS / "ch5-example3-F2.toml", method="nlp")
        out[method] = special_formation(p.agents, p.formations, p.probabilities, params=p.method, seed=p.seed)
    return prob, out


# ---------------------------------------------------------------------------
# checks on matplotlib's objects
# ---------------------------------------------------------------------------


def _renderer(fig):
    fig.draw_without_rendering()
    return fig.canvas.get_renderer()


def _area(b1, b2) -> float:
    w = min(b1.x1, b2.x1) - max(b1.x0, b2.x0)
    h = min(b1.y1, b2.y1) - max(b1.y0, b2.y0)
    return max(w, 0.0) * max(h, 0.0)


def _data_axes(fig):
    return [ax for ax in fig.axes if ax.get_visible() and ax.has_data()]


def _titled(ax) -> bool:
    return any(ax.get_title(loc=loc) for loc in ("left", "center", "right"))


def check_axes(fig, *, maps: int = 0):
    """Every data axes has x and y labels and a title (or the figure one); ``maps`` of them are
    equal-aspect maps whose axes are in units."""
    axes = _data_axes(fig)
    assert axes
    sup = fig._suptitle.get_text() if fig._suptitle is not None else ""
    n_maps = 0
    for ax in axes:
        shared = ax.get_shared_x_axes().get_siblings(ax)
        assert ax.get_xlabel() or any(o.get_xlabel() for o in axes if o in shared or o.bbox.bounds == ax.bbox.bounds), \
            "x label"
        assert ax.get_ylabel(), "y label"
        assert _titled(ax) or sup or any(_titled(o) for o in axes if o.bbox.bounds == ax.bbox.bounds), "title"
        if ax.get_aspect() == 1.0:
            n_maps += 1
            assert style.LENGTH_UNIT in ax.get_xlabel() and style.LENGTH_UNIT in ax.get_ylabel()
    assert n_maps == maps


def check_legend_outside(fig):
    """There is a legend and none of the figure's legends overlaps a data area."""
    r = _renderer(fig)
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)
    assert legends, "no legend"
    for leg in legends:
        lb = leg.get_window_extent(r)
        for ax in _data_axes(fig):
            assert _area(lb, ax.get_window_extent(r)) < 1.0, f"legend over the data of {ax.get_title(loc='left') or ax.get_title()!r}"
    return legends


def legend_texts(fig) -> list[str]:
    out = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    for ax in fig.axes:
        if ax.get_legend() is not None:
            out += [t.get_text() for t in ax.get_legend().get_texts()]
    return out


def check_numbers_clear(ax, markers: np.ndarray, numbers: int, *, distinct: bool = True):
    """The agent numbers (texts "1".."numbers") cover no marker centre and (``distinct``) no other number."""
    fig = ax.figure
    r = _renderer(fig)
    texts = [t for t in ax.texts if t.get_text().isdigit() and 1 <= int(t.get_text()) <= numbers]
    assert texts
    boxes = [t.get_window_extent(r) for t in texts]
    pts = ax.transData.transform(np.asarray(markers, dtype=float).reshape(-1, 2))
    for t, b in zip(texts, boxes):
        inside = (pts[:, 0] > b.x0 + 0.5) & (pts[:, 0] < b.x1 - 0.5) & (pts[:, 1] > b.y0 + 0.5) & (pts[:, 1] < b.y1 - 0.5)
        assert not inside.any(), f"number {t.get_text()} covers a marker"
    if distinct:
        for (t1, b1), (t2, b2) in itertools.combinations(zip(texts, boxes), 2):
            assert _area(b1, b2) < 1.0, f"numbers {t1.get_text()} and {t2.get_text()} overlap"


def check_png(path: Path, fig_width_in: float | None = None):
    """A PNG at the style's resolution, at least a printed column wide."""
    with Image.open(path) as im:
        assert im.format == "PNG"
        dpi = im.info.get("dpi")
        assert dpi is not None and abs(dpi[0] - style.DPI) < 1
        assert im.width >= 0.85 * style.SINGLE_COLUMN * style.DPI
        if fig_width_in is not None:
            assert im.width >= 0.85 * fig_width_in * style.DPI


def _lines_with(ax, y):
    y = np.asarray(y, dtype=float)
    return [ln for ln in ax.get_lines() if np.asarray(ln.get_ydata()).shape == y.shape
            and np.allclose(np.asarray(ln.get_ydata(), dtype=float), y, equal_nan=True)]


# ---------------------------------------------------------------------------
# Chapter 2 (the figures of `optformation run` on a formation problem)
# ---------------------------------------------------------------------------


def test_formation_run_figures(ch2, tmp_path):
    r = ch2
    fig = pf.plot_trajectories(r, title="Five elliptical agents, fixed mapping")
    check_axes(fig, maps=1)
    check_legend_outside(fig)
    texts = legend_texts(fig)
    assert any("initial" in t and "dashed" in t for t in texts) and any("final" in t for t in texts)
    assert any("slot" in t for t in texts)
    ax = fig.axes[0]
    check_numbers_clear(ax, np.concatenate([r.positions[0], r.targets(-1), r.positions[-1]]), r.n)
    # both ends numbered, 1-based
    nums = [t.get_text() for t in ax.texts if t.get_text().isdigit()]
    assert sorted(nums) == sorted([str(i + 1) for i in range(r.n)] * 2)
    save(fig, tmp_path / "trajectories.png")
    check_png(tmp_path / "trajectories.png", style.SINGLE_COLUMN)

    for f in (pf.plot_min_distance(r), pf.plot_headings(r), pf.plot_controls(r, "x"), pf.plot_controls(r, "y"),
              pf.plot_formation_error(r), pf.plot_communication(r)):
        check_axes(f)
        check_legend_outside(f)
        plt.close(f)
    # the formation error on a log scale, the communication plot's two axes in one legend
    fig = pf.plot_formation_error(r)
    assert fig.axes[0].get_yscale() == "log"
    plt.close(fig)
    fig = pf.plot_communication(r)
    assert len(fig.axes) == 2 and fig.axes[1].get_ylabel()
    texts = legend_texts(fig)
    assert any("per step" in t for t in texts) and any("total" in t for t in texts)
    plt.close(fig)


def test_save_figures_writes_png_and_a_720_pixel_gif(ch2, tmp_path, monkeypatch):
    monkeypatch.setattr(pf, "_ffmpeg_available", lambda: False)  # the MP4 is skipped silently without ffmpeg
    paths = pf.save_figures(ch2, tmp_path, animate=True, title="ch2-example1")
    names = [p.name for p in paths]
    assert names[-1] == "animation.gif" and "animation.mp4" not in names
    for p in paths:
        assert p.is_file()
        if p.suffix == ".png":
            check_png(p)
    with Image.open(tmp_path / "animation.gif") as im:
        assert im.width == style.GIF_WIDTH_PX and im.height % 2 == 0
        assert im.n_frames == ch2.steps + 1  # 31 states <= max_frames


@pytest.mark.skipif(not pf._ffmpeg_available(), reason="ffmpeg not on PATH (the MP4 is skipped)")
def test_mp4_when_ffmpeg_is_present(ch2, tmp_path):
    paths = pf.save_animation(ch2, tmp_path / "a.gif", max_frames=6)
    assert [p.suffix for p in paths] == [".gif", ".mp4"] and paths[1].stat().st_size > 0


def test_formation_error_jump_is_the_mapping_change(ch2_random):
    """Chapter 2, Example 3: the error jumps where the random mapping changes; the figure says so."""
    r = ch2_random
    # mapping changes from the mapping record, and from the communication record (a second record of it)
    changes = np.flatnonzero(np.any(r.mapping[1:] != r.mapping[:-1], axis=1)) + 1
    assert changes.size and np.array_equal(changes, np.flatnonzero(r.communications[1:] > 0) + 1)
    jumps = r.formation_error[changes] - r.formation_error[changes - 1]
    assert jumps.max() > 0  # the error does jump up at a change
    fig = pf.plot_formation_error(r)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    rug = [ln for ln in ax.get_lines() if ln.get_marker() == "|"]
    assert len(rug) == 1 and np.allclose(rug[0].get_xdata(), r.t[changes])
    k = int(changes[np.argmax(jumps)])
    notes = [t for t in ax.texts if "mapping changed" in t.get_text()]
    assert len(notes) == 1 and np.allclose(notes[0].xy, (r.t[k], r.formation_error[k]))
    # the error under the final mapping, recomputed here by brute force: no jumps from re-mapping
    e = r.positions - r.formation[r.mapping[-1]][None]
    e = e - e.mean(axis=1, keepdims=True)
    final = np.hypot(e[..., 0], e[..., 1]).sum(axis=1)
    assert _lines_with(ax, final)
    assert any("mapping changed" in t for t in legend_texts(fig))
    plt.close(fig)
    fig = pf.plot_trajectories(r)
    check_axes(fig, maps=1)
    check_legend_outside(fig)
    check_numbers_clear(fig.axes[0], np.concatenate([r.positions[0], r.targets(-1), r.positions[-1]]), r.n,
                        distinct=False)
    plt.close(fig)


# ---------------------------------------------------------------------------
# Chapter 4
# ---------------------------------------------------------------------------


def test_event_triggered_figures(ch4):
    prob, (res, ctrl), (bres, bctrl) = ch4
    for f, maps in ((pe.plot_trajectories(res), 1), (pe.plot_distance_to_formation(res, reference=80), 0),
                    (pe.plot_controls(res, ctrl, "x"), 0), (pe.plot_controls(res, ctrl, "y"), 0),
                    (pe.plot_min_distance(res), 0), (pe.plot_headings(res), 0),
                    (pe.plot_collision_distance(res, ctrl), 0)):
        check_axes(f, maps=maps)
        check_legend_outside(f)
        plt.close(f)
    fig = pe.plot_distance_to_formation(res, reference=80)
    assert fig.axes[0].get_yscale() == "log"
    plt.close(fig)
    fig = pe.plot_events(res, ctrl)
    check_axes(fig)
    plt.close(fig)
    # the comparison: panel titles neither collide nor leave the figure
    fig = pe.plot_comparison([("event-triggered", res, ctrl), ("time-triggered", bres, bctrl)], title=prob.title,
                             reference=80)
    check_axes(fig)
    check_legend_outside(fig)
    r = _renderer(fig)
    titles = [ax.title if ax.get_title() else ax._left_title for ax in fig.axes] + [fig._suptitle]
    boxes = [t.get_window_extent(r) for t in titles]
    for b1, b2 in itertools.combinations(boxes, 2):
        assert _area(b1, b2) < 1.0
    fb = fig.bbox
    for b in boxes:
        assert b.x0 >= fb.x0 - 0.5 and b.x1 <= fb.x1 + 0.5 and b.y1 <= fb.y1 + 0.5
    assert fig.axes[0].get_yscale() == "log"
    plt.close(fig)


# ---------------------------------------------------------------------------
# Chapter 5 and the demo
# ---------------------------------------------------------------------------


def _brute_expected_sum(X, formations, q) -> float:
    """sum_s q_s min over all permutations of sum_j |x_j - f^s_perm(j)| (five agents: 120 permutations)."""
    X = np.asarray(X, dtype=float)
    total = 0.0
    for qs, F in zip(q, formations):
        F = np.asarray(F, dtype=float)
        best = min(np.hypot(*(X - F[list(p)]).T).sum() for p in itertools.permutations(range(len(F))))
        total += float(qs) * best
    return total


def test_special_formation_figure_like_the_run(ch5, tmp_path):
    """The figure `optformation run` writes for ch5-example3-F2: math in the title, costs written, agents
    not in the formations' colours, numbers clear of the markers, legend outside."""
    prob, res = ch5
    a, b = prob.agents.semi_axes
    X = res["thesis"].positions
    fig = pr.plot_special_formation(prob.formations, prob.agents.positions, X, a=a, b=b,
                                    headings=res["thesis"].headings, current_headings=prob.agents.headings,
                                    names=prob.formation_names, probabilities=prob.probabilities,
                                    title=prob.title + "\nthesis (sum)")
    ax = fig.axes[0]
    check_axes(fig, maps=1)
    check_legend_outside(fig)
    title = ax.get_title()
    assert "F^2" not in title.replace("$F^{2}$", "") and "$F^{2}$" in title
    m = re.search(r"E\[sum\] = ([0-9.]+)", title)
    assert m and float(m.group(1)) == pytest.approx(_brute_expected_sum(X, prob.formations, prob.probabilities),
                                                    rel=1e-3)
    # agents drawn in the agent colours, formations as hollow markers in no agent colour
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Ellipse as EllipsePatch

    agent_rgba = {to_rgba(c)[:3] for c in style.AGENT_COLORS}
    filled = [p for p in ax.patches if isinstance(p, EllipsePatch) and p.get_facecolor()[3] > 0]
    assert len(filled) == prob.n and np.allclose([p.center for p in filled], X)
    assert all(p.get_edgecolor()[:3] in agent_rgba for p in filled)
    forms = [ln for ln in ax.get_lines() if ln.get_label().startswith("$F^")]
    assert len(forms) == len(prob.formations)
    assert len({ln.get_marker() for ln in forms}) == len(forms)
    for ln in forms:
        assert ln.get_markerfacecolor() == "none" and to_rgba(ln.get_markeredgecolor())[:3] not in agent_rgba
    markers = np.concatenate([np.asarray(F, dtype=float) for F in prob.formations] + [prob.agents.positions])
    check_numbers_clear(ax, markers, prob.n)
    save(fig, tmp_path / "special_formation.png")
    check_png(tmp_path / "special_formation.png")


def test_demo_special_formation_panels_carry_their_costs(ch5):
    prob, res = ch5
    a, b = prob.agents.semi_axes
    panels = {"NLP, sum": res["nlp"].positions, "thesis (Alg. 10 + Theorem 4)": res["thesis"].positions,
              "thesis's printed P_2(e)": np.asarray(prob.reference.positions, dtype=float)}
    fig = pr.plot_comparison(prob.formations, prob.agents.positions, panels, a=a, b=b,
                             headings=res["nlp"].headings, current_headings=prob.agents.headings,
                             probabilities=prob.probabilities, title=prob.title)
    check_axes(fig, maps=3)
    check_legend_outside(fig)
    for ax, X in zip(fig.axes, panels.values()):
        t = ax.get_title(loc="left")
        m = re.search(r"E\[sum\] = ([0-9.]+)", t)
        assert m and float(m.group(1)) == pytest.approx(_brute_expected_sum(X, prob.formations, prob.probabilities),
                                                        rel=1e-3)
        assert "min clearance" in t
    assert "$P_{2}(e)$" in fig.axes[2].get_title(loc="left")
    plt.close(fig)


def test_demo_separations_grid():
    from optformation.separation import min_distance

    try:
        from optformation.commands.demo import DEMO_PAIRS
    except ImportError:
        from optformation.demo import DEMO_PAIRS
    fig = pg.plot_pairs_grid(DEMO_PAIRS, title="Minimum distance, closest points and common tangents")
    check_axes(fig, maps=len(DEMO_PAIRS))
    check_legend_outside(fig)
    for ax, (label, e1, e2) in zip(fig.axes, DEMO_PAIRS):
        assert ax.get_title(loc="left").startswith("(") and label in ax.get_title(loc="left")
        d = min_distance(e1, e2)
        texts = [t.get_text() for t in ax.texts]
        if d.overlap:
            assert any("d = 0" in t for t in texts)
        else:
            seg = [ln for ln in ax.get_lines() if ln.get_label() == "minimum distance"][0].get_xydata()
            assert f"$d$ = {np.linalg.norm(seg[1] - seg[0]):.3g}" in texts  # the value written is the segment's length
        markers = np.concatenate([ln.get_xydata() for ln in ax.get_lines() if ln.get_marker() in ("o", ".", "*")])
        check_numbers_clear(ax, markers, 2)
    plt.close(fig)


def test_mapping_figure():
    from optformation.mapping_compare import THESIS_TABLE_2_1, compare_mapping

    res = compare_mapping(ns=(3, 5, 10), etas=(0, 5), seeds=2, patience=10, max_rounds=200)
    fig = pm.plot_mapping_gap(res)
    check_axes(fig)
    check_legend_outside(fig)
    ax_gap, ax_time, ax_rounds, ax_thesis = fig.axes
    assert ax_gap.get_yscale() == "log" and "%" in ax_gap.get_ylabel()
    _renderer(fig)
    assert "0" not in [t.get_text() for t in ax_gap.get_yticklabels()]
    # one colour and one marker per heuristic, each line the mean gap of the comparison's rows (in per cent)
    lines = [ln for ln in ax_gap.get_lines() if ln.get_linestyle() != "None"]
    assert len({ln.get_color() for ln in lines}) == len(lines) >= 3
    assert len({ln.get_marker() for ln in lines}) == len(lines)
    for ln in lines:
        mapper = next(m for m, lab in __import__("optformation.mapping_compare", fromlist=["LABELS"]).LABELS.items()
                      if ln.get_label().startswith(lab))
        for n, y in zip(ln.get_xdata(), ln.get_ydata()):
            row = res.row(mapper, int(n), 5)
            assert y == pytest.approx(100 * row["gap_mean"])
    # the thesis's Table 2.1 rounds on their own panel only
    rounds = [v[0] for _, v in sorted(THESIS_TABLE_2_1.items())]
    assert _lines_with(ax_thesis, rounds)
    for ax in (ax_gap, ax_time, ax_rounds):
        assert not _lines_with(ax, rounds)
    assert "thesis" in ax_thesis.get_title(loc="left")
    plt.close(fig)


def test_bench_figures(tmp_path):
    try:
        from optformation.commands.bench import run_bench
    except ImportError:
        from optformation.bench import run_bench
    rows = run_bench("mapping", quick=True, progress=False, verbose=False, out_dir=tmp_path)
    fig = pb.plot_bench("mapping", rows)
    check_axes(fig)
    check_legend_outside(fig)
    aq, at = fig.axes
    assert aq.get_yscale() == "log" and "%" in aq.get_ylabel() and "ms" in at.get_ylabel()
    # the plotted gaps are the per-cent gaps to the best cost of each instance, recomputed here
    expect = []
    for inst in dict.fromkeys(r["instance"] for r in rows):
        costs = [r["cost (sum of distances)"] for r in rows if r["instance"] == inst]
        expect += [100 * (c / min(costs) - 1) for c in costs if c > min(costs)]
    plotted = np.concatenate([ln.get_ydata() for ln in aq.get_lines() if ln.get_transform() == aq.transData])
    assert np.allclose(np.sort(plotted), np.sort(expect))
    best = sum(1 for r in rows if r["cost (sum of distances)"] == min(
        x["cost (sum of distances)"] for x in rows if x["instance"] == r["instance"]))
    zero = [ln for ln in aq.get_lines() if ln.get_marker() == "v"]  # the best of each instance (ties included)
    assert sum(len(ln.get_xdata()) for ln in zero) == best
    plt.close(fig)
    rows = run_bench("distance", quick=True, progress=False, verbose=False, out_dir=tmp_path)
    fig = pb.plot_bench("distance", rows, tmp_path / "bench-distance.png")
    assert fig.axes[1].get_ylabel() == f"time per pair ({style.MICRO}s)"
    check_png(tmp_path / "bench-distance.png", style.DOUBLE_COLUMN)


def test_style_helpers():
    assert style.tex("located in F^2") == "located in $F^{2}$"
    assert style.tex("printed P_1(e)") == "printed $P_{1}(e)$"
    assert style.tex("random mapping (eta = 10)") == r"random mapping ($\eta$ = 10)"
    assert style.tex("theta and beta") == r"$\theta$ and $\beta$"
    assert style.tex("already $F^2$") == "already $F^2$"
    assert style.figsize("double", 0.5) == (style.DOUBLE_COLUMN, style.DOUBLE_COLUMN / 2)
    from matplotlib.colors import to_rgba

    cols = [to_rgba(c) for c in style.AGENT_COLORS]
    assert len(set(cols)) == len(cols) == 10
    assert len({s["color"] for s in map(style.series_style, range(8))}) == 8
