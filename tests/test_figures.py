"""The PNG figures (adaptive_tracking.viz.figures): which files a set of runs gets, their pixel size
(figure inches x DPI), the layout (fixed margins when every panel's labels fit, tight_layout
when they do not, so that no label leaves the canvas or crosses the next panel), and that the
panels reused from one PNG to the next draw pixel for pixel what a fresh figure per PNG draws."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

from adaptive_tracking.viz import figures
from adaptive_tracking.viz.figures import DPI, _Figure, write_figures
from adaptive_tracking.simulation import SimulationResult


def _run(samples: int = 301, scale: float = 1.0, lyapunov: bool = True) -> SimulationResult:
    t = np.linspace(0.0, 3.0, samples)
    x_d = np.column_stack([np.cos(t), np.sin(t)])
    return SimulationResult(
        t=t, q=np.zeros((samples, 3)), dq=np.zeros((samples, 3)), x=x_d + 1e-3 * np.exp(-t)[:, None],
        dx=np.zeros((samples, 2)), x_d=x_d, dx_d=np.zeros((samples, 2)),
        tau=scale * np.column_stack([np.sin(t), np.cos(t), t]),
        theta_k_hat=np.ones((samples, 3)), theta_d_hat=scale * np.ones((samples, 7)),
        lyapunov=np.exp(-t) if lyapunov else None, duration=3.0)


def test_two_runs_get_every_figure_at_the_set_size(tmp_path):
    written = write_figures(tmp_path, {"abttc": _run(), "ajac": _run()}, case=1)
    assert [p.name for p in written] == [
        "path.png", "tracking_error.png", "tracking_error_norm.png", "torque.png",
        "kinematic_estimates.png", "dynamic_estimates.png", "lyapunov.png"]
    for path in written:
        with Image.open(path) as image:
            height = 4.6 if path.name == "path.png" else 3.6
            assert image.size == (round(2 * 5.2 * DPI), round(height * DPI))
            # not blank: the curves, labels and titles are drawn
            pixels = np.asarray(image.convert("L"))
            assert (pixels < 128).mean() > 0.005


def test_the_fixed_margins_hold_ordinary_labels():
    figure = _Figure(2)
    for ax in figure.start("ordinary"):
        ax.plot([0, 40], [0, 15])
        ax.set_xlabel("t (s)")
        ax.set_ylabel("torque (N m)")
        ax.set_title("ABTTC", y=1.0)
    figure.canvas.draw()
    assert figure._fits()


def test_labels_that_do_not_fit_get_tight_layout(tmp_path):
    """8-character tick labels and a long axis label overflow the fixed gap between the panels:
    save() lays the figure out again, after which every panel fits."""
    figure = _Figure(2)
    for ax in figure.start("long labels"):
        ax.plot([0, 1], [-0.00012, -0.00018])
        ax.set_ylabel("a long axis label\nover two lines (N m)")
    left_before = figure.figure.subplotpars.left
    figure.canvas.draw()
    assert not figure._fits()
    figure.save(tmp_path / "long.png")
    assert figure._fits()
    assert figure.figure.subplotpars.left != left_before
    with Image.open(tmp_path / "long.png") as image:
        assert image.size == (round(10.4 * DPI), round(3.6 * DPI))


class _FreshEachTime(figures._Figure):
    """A new Agg figure for every PNG: the reference the reused panels must reproduce."""

    def start(self, title: str, height: float = 3.6):
        self.__init__(len(self.axes))
        return super().start(title, height)


def _diverged(run: SimulationResult) -> SimulationResult:
    return replace(run, diverged=True, diverged_at=1.5, divergence_reason="test")


@pytest.mark.parametrize("runs", [
    {"abttc": _run(), "ajac": _diverged(_run(lyapunov=False))},
    # tiny torques: 8-character tick labels, so the torque figure alone falls back to
    # tight_layout and the next figure must get the fixed margins back
    {"abttc": _run(scale=-1.2e-4), "ajac": _run(scale=-1.5e-4)},
    {"abttc": _run()},
])
def test_reused_panels_draw_what_fresh_figures_draw(tmp_path, monkeypatch, runs):
    reused = write_figures(tmp_path / "reused", runs, case=1)
    monkeypatch.setattr(figures, "_Figure", _FreshEachTime)
    fresh = write_figures(tmp_path / "fresh", runs, case=1)
    assert [p.name for p in reused] == [p.name for p in fresh]
    for a, b in zip(reused, fresh):
        with Image.open(a) as first, Image.open(b) as second:
            assert np.array_equal(np.asarray(first), np.asarray(second)), a.name


def test_a_divergence_mark_at_the_right_edge_is_drawn_inside_the_panel(tmp_path):
    """A run stopped by its divergence ends there: the "diverged" label goes left of the line,
    inside the panel, so the figure keeps its fixed margins (no second layout); an early
    divergence keeps its label right of the line."""
    figure = _Figure(2)
    axes = figure.start("divergence at the end")
    for ax in axes:
        ax.plot([0.0, 13.1], [0.0, 1.0])
    figures._mark_divergence(axes[0], replace(_run(), diverged=True, diverged_at=2.0))
    figures._mark_divergence(axes[1], replace(_run(), diverged=True, diverged_at=13.1))
    figure.canvas.draw()
    assert figure._fits()
    renderer = figure.canvas.get_renderer()
    for ax, side in zip(axes, ("left", "right")):
        label = ax.texts[0].get_window_extent(renderer)
        line = ax.transData.transform((ax.lines[-1].get_xdata()[0], 0.0))[0]
        panel = ax.get_window_extent(renderer)
        assert panel.x0 <= label.x0 and label.x1 <= panel.x1
        assert (label.x0 >= line) if side == "left" else (label.x1 <= line)


def _columns_of(t, columns):
    return np.minimum(((t - t[0]) * (columns / (t[-1] - t[0]))).astype(int), columns - 1)


@pytest.mark.parametrize("signal", ["random walk", "spikes", "steps"])
def test_the_envelope_keeps_every_columns_extremes_and_ends(signal):
    """Per pixel column the kept samples have the column's smallest and largest value and its
    first and last sample, so the line drawn covers the same pixels of every column and joins
    the columns as the whole signal does; kept in time order."""
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 40.0, 40001)
    y = {"random walk": np.cumsum(rng.standard_normal(t.size)),
         "spikes": np.where(rng.random(t.size) < 0.001, 50.0, 0.0) + rng.standard_normal(t.size),
         "steps": np.floor(t / 7.3)}[signal]
    columns = 460
    kept = figures.envelope(t, y, columns)
    assert np.all(np.diff(kept) > 0) and kept.size <= 4 * columns
    whole, drawn = _columns_of(t, columns), _columns_of(t, columns)[kept]
    for column in range(columns):
        inside, kept_inside = y[whole == column], y[kept][drawn == column]
        assert kept_inside.min() == inside.min() and kept_inside.max() == inside.max()
        indices = np.flatnonzero(whole == column)
        assert {indices[0], indices[-1]} <= set(kept[drawn == column])


def test_the_envelope_keeps_short_or_broken_signals_whole():
    t = np.linspace(0.0, 40.0, 4001)  # the default 10 ms log: ~9 samples per column
    assert np.array_equal(figures.envelope(t, np.sin(t), 460), np.arange(t.size))
    long_t = np.linspace(0.0, 40.0, 40001)
    broken = np.sin(long_t)
    broken[20000:] = np.nan  # a diverged run's last samples
    assert np.array_equal(figures.envelope(long_t, broken, 460), np.arange(long_t.size))


def test_a_long_log_draws_the_picture_of_all_its_samples(tmp_path, monkeypatch):
    """40,000 samples per signal: the figures drawn from the envelope are those drawn from every
    sample but for antialiasing along the line (few pixels, by few levels)."""
    rng = np.random.default_rng(5)
    run = replace(_run(samples=40001), tau=np.cumsum(rng.standard_normal((40001, 3)), axis=0))
    decimated = write_figures(tmp_path / "envelope", {"abttc": run}, case=1)
    monkeypatch.setattr(figures, "envelope", lambda t, y, columns: np.arange(len(t)))
    whole = write_figures(tmp_path / "whole", {"abttc": run}, case=1)
    for a, b in zip(decimated, whole):
        with Image.open(a) as first, Image.open(b) as second:
            difference = np.abs(np.asarray(first.convert("RGB"), dtype=int)
                                - np.asarray(second.convert("RGB"), dtype=int)).max(axis=2)
        assert np.mean(difference > 0) < 0.05, a.name
        assert np.mean(difference > 64) < 0.01, a.name


def test_a_reused_figure_draws_the_next_call_as_a_fresh_one(tmp_path, monkeypatch):
    """The figure kept between write_figures calls (and warmed up by the figure process) draws a
    later call's PNGs pixel for pixel as new figures do."""
    figures.warm_up(2)
    write_figures(tmp_path / "before", {"abttc": _run(scale=-1.2e-4), "ajac": _diverged(_run())},
                  case=2)
    runs = {"abttc": _run(), "ajac": _run(lyapunov=False)}
    reused = write_figures(tmp_path / "reused", runs, case=1)
    monkeypatch.setattr(figures, "_Figure", _FreshEachTime)
    fresh = write_figures(tmp_path / "fresh", runs, case=1)
    for a, b in zip(reused, fresh):
        with Image.open(a) as first, Image.open(b) as second:
            assert np.array_equal(np.asarray(first), np.asarray(second)), a.name
