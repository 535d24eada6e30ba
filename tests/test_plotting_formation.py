"""Thesis-style figures of a simulation (optformation.plotting.formation)."""

from __future__ import annotations

import numpy as np
import pytest

from optformation.control.base import RotationStep
from optformation.control.proportional import ProportionalController
from optformation.errors import ValidationError
from optformation.geometry import EllipseArray
from optformation.plotting import formation as pf
from optformation.plotting import plt
from optformation.simulation import Simulation


class _Turn(RotationStep):
    name = "turn"

    def apply(self, ctx, u, u_phi):
        return np.full(ctx.state.n, 0.2)


@pytest.fixture(scope="module")
def result():
    E = EllipseArray([[0.0, 0.0], [6.0, 0.0], [0.0, 6.0]], [1.5, 1.0, 1.2], [0.5, 0.6, 0.4], [0.0, 0.5, 1.0])
    F = E.centers + np.array([[1.0, 8.0], [2.0, 7.0], [0.0, 9.0]])
    sim = Simulation(E, F, controller=ProportionalController(), rotation=_Turn(), dt=0.2, max_steps=25, tol=1e-9)
    return sim.run()


def _lines_with(ax, y):
    return [ln for ln in ax.get_lines() if np.asarray(ln.get_ydata()).shape == y.shape and np.allclose(ln.get_ydata(), y)]


def test_trajectories_show_paths_numbers_and_slots(result):
    fig = pf.plot_trajectories(result, every=5)
    ax = fig.axes[0]
    for i in range(result.n):
        assert _lines_with(ax, result.positions[:, i, 1]), f"path of agent {i + 1}"
    texts = [t.get_text() for t in ax.texts]
    for i in range(result.n):
        assert texts.count(str(i + 1)) == 2  # at the start and at the end, 1-based
    offsets = [c.get_offsets() for c in ax.collections if hasattr(c, "get_offsets") and len(c.get_offsets())]
    assert any(np.allclose(o, result.positions[0]) for o in offsets)  # initial triangles
    slots = [ln for ln in ax.get_lines() if ln.get_label() == "formation slot"]
    assert len(slots) == 1 and np.allclose(slots[0].get_xydata(), result.targets(-1))
    assert slots[0].get_markerfacecolor() == "none"  # slots hollow
    # agents: dashed outlines at the start, filled ellipses at the end, exactly the recorded poses
    from matplotlib.patches import Ellipse as EllipsePatch

    patches = [p for p in ax.patches if isinstance(p, EllipsePatch)]
    assert len(patches) == 2 * result.n
    for k, group in ((0, patches[: result.n]), (-1, patches[result.n:])):
        E = result.ellipses(k)
        for i, p in enumerate(group):
            assert np.allclose(p.center, E.centers[i])
            assert np.isclose(p.width, 2 * E.a[i]) and np.isclose(p.height, 2 * E.b[i])
            assert np.isclose(np.radians(p.angle), E.headings[i])
            assert (p.get_facecolor()[3] > 0) == (k == -1)  # filled only at the end
    # snapshots every 5 steps: 4 collections of n ellipses (steps 5, 10, 15, 20)
    from matplotlib.collections import LineCollection

    snaps = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(snaps) == 4 and all(len(c.get_segments()) == result.n for c in snaps)
    plt.close(fig)
    # no snapshots unless asked for (they clutter the figure)
    fig = pf.plot_trajectories(result)
    assert not [c for c in fig.axes[0].collections if isinstance(c, LineCollection)]
    plt.close(fig)


def test_time_series_plot_the_records(result):
    fig = pf.plot_min_distance(result, d_safe=0.5)
    ax = fig.axes[0]
    for i in range(result.n):
        assert _lines_with(ax, result.min_distance[:, i])
    assert _lines_with(ax, np.array([0.5, 0.5]))
    plt.close(fig)

    fig = pf.plot_headings(result)
    for i in range(result.n):
        assert _lines_with(fig.axes[0], np.degrees(result.headings[:, i]))
    plt.close(fig)

    fig = pf.plot_formation_error(result)
    assert _lines_with(fig.axes[0], result.formation_error)
    assert _lines_with(fig.axes[0], result.stop_error)
    assert fig.axes[0].get_yscale() == "log"
    plt.close(fig)

    for comp, c in (("x", 0), ("y", 1)):
        fig = pf.plot_controls(result, comp)
        assert fig.axes[0].get_ylabel().startswith(f"$u_{comp}$")
        for i in range(result.n):
            assert _lines_with(fig.axes[0], result.controls[:, i, c])
        plt.close(fig)
    fig = pf.plot_controls(result, "phi")
    assert _lines_with(fig.axes[0], result.heading_rates[:, 0])
    plt.close(fig)

    fig = pf.plot_communication(result)
    assert _lines_with(fig.axes[0], result.communications.astype(float))
    assert _lines_with(fig.axes[1], np.cumsum(result.communications).astype(float))
    plt.close(fig)


def test_bad_arguments(result):
    with pytest.raises(ValidationError):
        pf.plot_controls(result, "z")
    with pytest.raises(ValidationError):
        pf.plot_info(result, "avoidance.nothing")


def test_save_figures_and_animation(result, tmp_path):
    from PIL import Image

    paths = pf.save_figures(result, tmp_path, animate=True, title="test")
    names = {p.name for p in paths}
    assert {"trajectories.png", "min_distance.png", "headings.png", "formation_error.png", "controls_x.png",
            "controls_y.png", "communication.png", "animation.gif"} <= names
    for p in paths:
        assert p.is_file() and p.stat().st_size > 0
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(tmp_path / "animation.gif") as im:
        assert im.n_frames == result.steps + 1  # 26 states <= max_frames: every state is a frame
    gif = pf.animate(result, tmp_path / "short.gif", max_frames=5)
    with Image.open(gif) as im:
        assert im.n_frames == 5
