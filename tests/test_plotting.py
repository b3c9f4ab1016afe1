"""Plotting functions return figures with the right content."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import mfpt_jax as mj
from mfpt_jax import experiments as ex
from mfpt_jax import plotting as pl

MAP = """
S..#....
...#.##.
...#..#.
......#G
"""


@pytest.fixture(scope="module")
def env():
    return mj.GridWorld.from_ascii(MAP)


def test_importing_the_package_does_not_import_matplotlib():
    code = (
        "import sys, mfpt_jax, mfpt_jax.experiments; print('matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip() == "False", out.stderr


def test_landscape_clips_at_600_draws_obstacles_and_keeps_inf_at_the_top(env):
    mu = np.arange(env.num_states, dtype=float) * 100.0
    mu[0] = np.inf
    fig = pl.landscape(env, mu)
    assert isinstance(fig, Figure)
    heat, obstacles = fig.axes[0].images[:2]
    assert heat.get_clim() == (0.0, 600.0)
    img = np.ma.filled(heat.get_array(), np.nan)
    assert np.nanmax(img) == 600.0 and img[env.free].size == env.num_states
    assert np.all(np.isnan(img[~env.free]))
    assert img[0, 0] == 600.0  # the inf state (cell (0, 0)) shows as clipped
    # the obstacle layer is opaque exactly on obstacle cells
    obs = np.ma.filled(obstacles.get_array(), np.nan)
    np.testing.assert_array_equal(~np.isnan(obs), ~env.free)


def test_landscapes_draw_one_heatmap_per_stage_with_one_colour_bar(env):
    mus = [np.full(env.num_states, 10.0 * k) for k in range(4)]
    fig = pl.landscapes(env, mus, ["a", "b", "c", "d"])
    heatmaps = [ax for ax in fig.axes if ax.get_title() in "abcd" and ax.images]
    assert len(heatmaps) == 4
    assert len(fig.axes) == 5  # four panels + one colour bar


def test_policy_arrows_draw_one_arrow_per_moving_non_goal_state(env):
    policy = np.full(env.num_states, 2)  # E everywhere
    policy[:3] = 8  # stay: no arrow
    path = [env.start, 1, 2]
    fig = pl.policy_arrows(env, policy, path)
    ax = fig.axes[0]
    (quiver,) = ax.collections
    assert quiver.N == env.num_states - 1 - 3
    np.testing.assert_allclose(quiver.U, 1.0)  # E = +x
    np.testing.assert_allclose(quiver.V, 0.0)
    traj = [ln for ln in ax.lines if ln.get_label() == "trajectory"]
    np.testing.assert_array_equal(traj[0].get_xdata(), [0, 1, 2])


def test_scaling_panels_have_log_axes_and_one_line_per_algorithm():
    rows = [
        {
            "algorithm": a,
            "num_states": S,
            "seed": k,
            "iterations_to_optimal": S * (k + 1) * (10 if a == "q_learning" else 1),
            "compute_time_s": 0.01 * S,
            "converged": True,
        }
        for a in ("q_learning", "mfpt_q", "dyna_q", "mfpt_dyna")
        for S in (100, 400, 1600)
        for k in range(8)
    ]
    summary = ex.summarize(rows, metrics=("iterations_to_optimal", "compute_time_s"))
    fig = pl.scaling_panels(summary, suptitle="test")
    axes = fig.axes
    assert len(axes) == 4
    for ax in axes:
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert [ln.get_label() for ln in axes[2].lines] == ["Q-learning", "MFPT-Q"]
    q_line = axes[2].lines[0]
    np.testing.assert_array_equal(q_line.get_xdata(), [100, 400, 1600])
    np.testing.assert_allclose(q_line.get_ydata(), [4500, 18000, 72000])  # medians
    assert axes[2].lines[1].get_linewidth() > q_line.get_linewidth()  # MFPT thick


def test_training_time_stacks_moving_and_compute_time():
    summary = [
        {
            "algorithm": a,
            "num_states": S,
            "iterations_to_optimal": 1000.0,
            "compute_time_s": 2.0,
        }
        for a in ("q_learning", "mfpt_q")
        for S in (100, 800)
    ]
    fig = pl.training_time(
        summary, step_time_s=0.5, families=(("q_learning", "mfpt_q"),)
    )
    patches = fig.axes[0].patches
    assert len(patches) == 2 * 2 * 2  # (moving, compute) x sizes x algorithms
    heights = sorted({round(p.get_height(), 6) for p in patches})
    assert heights == [2.0, 500.0]


def test_world_3d_draws_obstacle_voxels_and_the_trajectory():
    env = mj.GridWorld.from_ascii("S..\n.#.\n...\n\n...\n.#.\n..G")
    path = [env.start, 1, 2]
    fig = pl.world_3d(env, path)
    ax = fig.axes[0]
    assert ax.name == "3d"
    (traj,) = [ln for ln in ax.lines if ln.get_label() == "trajectory"]
    xs, ys, zs = traj.get_data_3d()
    np.testing.assert_allclose(xs, [0.5, 1.5, 2.5])
    np.testing.assert_allclose(zs, 0.5)
    assert len(ax.collections) >= 2 + 1  # voxels faces + start + goal
    with pytest.raises(ValueError, match="3D"):
        pl.world_3d(mj.GridWorld.from_ascii(MAP))


def test_plots_reject_arrays_of_the_wrong_shape(env):
    with pytest.raises(ValueError, match="mu must have shape"):
        pl.landscape(env, np.zeros(3))
    with pytest.raises(ValueError, match="policy must have shape"):
        pl.policy_arrows(env, np.zeros(3, int))


def test_save_writes_a_png(tmp_path, env):
    path = pl.save(pl.world_2d(env), tmp_path / "sub" / "w.png")
    assert open(path, "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_landscape_colour_scale_adapts_to_a_small_world(env):
    # MFPTs 0..S-1 (far below the paper's 600): the scale is their 99th percentile
    mu = np.arange(env.num_states, dtype=float)
    mu[1] = np.inf
    finite = mu[np.isfinite(mu) & (mu > 0)]
    fig = pl.landscape(env, mu)
    heat = fig.axes[0].images[0]
    assert heat.get_clim() == (0.0, pytest.approx(np.percentile(finite, 99)))
    # the free cells take many distinct colours, not one flat one
    colours = heat.cmap(heat.norm(np.ma.filled(heat.get_array(), np.nan)[env.free]))
    assert len({tuple(np.round(c, 3)) for c in colours}) > env.num_states // 2
    # an explicit vmax is kept
    assert pl.landscape(env, mu, vmax=600).axes[0].images[0].get_clim() == (0, 600)


def test_color_limit_takes_the_paper_clip_only_where_the_values_reach_it():
    assert pl.color_limit(np.linspace(0, 3000, 101)) == 600.0
    assert pl.color_limit(np.array([0.0, 1.0, 2.0, 4.0, np.inf])) == pytest.approx(
        np.percentile([1.0, 2.0, 4.0], 99)
    )
    # several panels share one scale; nothing finite but the goal gives 1
    assert pl.color_limit([np.array([0.0, np.inf]), np.array([5.0])]) == 5.0
    assert pl.color_limit(np.array([0.0, np.inf, np.inf])) == 1.0
    with pytest.raises(ValueError, match="percentile"):
        pl.color_limit(np.ones(3), percentile=0)


def test_landscape_rejects_a_vmax_that_is_not_auto_or_positive(env):
    for bad in ("max", 0.0, -1.0, True):
        with pytest.raises(ValueError, match="vmax"):
            pl.landscape(env, np.zeros(env.num_states), vmax=bad)


def test_figures_render_as_png_in_a_notebook(env):
    fig = pl.world_2d(env)
    png = fig._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    # IPython's own formatter picks it up (what a fresh kernel's display uses)
    IPython = pytest.importorskip("IPython")
    formatter = IPython.core.formatters.PNGFormatter()
    assert formatter(fig) == png


def _canvas_size(fig):
    return FigureCanvasAgg(fig).get_width_height()


def _title_boxes(fig):
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    texts = [ax.title for ax in fig.axes if ax.get_title()]
    if fig._suptitle is not None:
        texts.append(fig._suptitle)
    return [t.get_window_extent(renderer) for t in texts]


def test_scaling_panel_titles_do_not_overlap_each_other_or_the_suptitle():
    algs = (*pl.Q_FAMILY, *pl.DYNA_FAMILY)
    rows = [
        {
            "algorithm": a,
            "num_states": S,
            "seed": k,
            "iterations_to_optimal": S * (k + 1),
            "compute_time_s": 0.01 * S,
            "converged": True,
        }
        for a in algs
        for S in (100, 400)
        for k in range(3)
    ]
    summary = ex.summarize(rows, metrics=("iterations_to_optimal", "compute_time_s"))
    fig = pl.scaling_panels(summary, suptitle="2D grids, 20 % obstacles, 3 seeds")
    boxes = _title_boxes(fig)
    assert len(boxes) == 5
    for i, a in enumerate(boxes):
        for b in boxes[i + 1 :]:
            assert not a.overlaps(b), (a, b)
    # every title lies inside the figure
    width, height = _canvas_size(fig)
    for b in boxes:
        assert b.x0 >= 0 and b.x1 <= width and b.y1 <= height


def test_a_scaling_axis_over_few_decades_labels_more_than_one_tick():
    rows = [
        {"algorithm": "q_learning", "num_states": S, "seed": 0, "compute_time_s": 1.0}
        for S in (28, 81, 160, 319)
    ]
    summary = ex.summarize(rows, metrics=("compute_time_s",))
    fig = pl.scaling(summary, "compute_time_s", ("q_learning",))
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    shown = [t for t in ax.xaxis.get_majorticklocs() if lo <= t <= hi]
    labels = [ax.xaxis.get_major_formatter()(t) for t in shown]
    assert labels == ["50", "100", "200"], labels
