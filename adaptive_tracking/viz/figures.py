"""PNG figures of runs, mirroring the paper's Figs. 3-9: end-effector path, tracking error,
control torque, kinematic and dynamic parameter estimates (true values dashed), with the
controllers side by side (ABTTC left, AJAC right), plus the Lyapunov function and, on pose
tasks, the orientation error.

Matplotlib with the Agg backend (no display). `write_figures(out_dir, runs, truth, case)` writes
the files and returns their paths; `runs` maps a label ("abttc", "ajac") to a SimulationResult.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

LABELS = {"abttc": "ABTTC", "ajac": "AJAC"}
DPI = 110


# Fixed margins (inches) around the panels: they hold 6-character tick labels ("-0.025") beside
# an axis label, and the suptitle over the panel titles (tight_layout chose at most 0.79 in on
# the left for the paper's figures). A figure whose labels do not fit (longer tick labels, a
# multi-line axis label) is laid out again with tight_layout (`_Figure.save`).
_LEFT, _RIGHT, _GAP, _BOTTOM, _TOP = 0.85, 0.15, 0.85, 0.6, 0.7


class _Figure:
    """A row of panels (one per run) on an Agg canvas, no pyplot (nothing to close, no global
    figure state, ~0.1 s less to import), reused for every PNG of one `write_figures` call:
    `start` empties the panels but keeps the axes and their tick objects (creating ticks is a
    quarter of a small figure's cost); the tests check that it draws pixel for pixel what a new
    figure per PNG draws.

    Why not simply tight_layout + savefig: tight_layout lays out every tick label once to
    measure it and savefig lays them out again to draw them; with auto-placed titles (which
    measure the y axis again) that was ~40 % of the figures' time. Here the figure is drawn once
    with fixed margins, the drawn text is checked to lie inside the figure (about a fifth of a
    draw: the ticks exist by then), and only a figure that does not fit is laid out by
    tight_layout and drawn again. The drawn buffer is written directly (savefig would draw a
    second time)."""

    def __init__(self, count: int) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.width = 5.2 * count
        self.figure = Figure(figsize=(self.width, 3.6), dpi=DPI)
        self.canvas = FigureCanvasAgg(self.figure)
        self.axes = self.figure.subplots(1, count, squeeze=False)[0]
        self._panel = (self.width - _LEFT - _RIGHT - _GAP * (count - 1)) / count
        self._used = False

    @property
    def columns(self) -> int:
        """Pixel columns of one panel at the fixed margins (a tight_layout panel has fewer)."""
        return int(np.ceil(self._panel * DPI))

    def start(self, title: str, height: float = 3.6):
        """Empty panels under a new suptitle, `height` inches tall, at the fixed margins;
        returns the axes. The axes are kept (not cleared: clearing drops their tick objects,
        which are most of a figure's cost), their contents removed and their settings reset."""
        figure = self.figure
        figure.set_size_inches(self.width, height)
        figure.suptitle(title)
        figure.subplots_adjust(left=_LEFT / self.width, right=1 - _RIGHT / self.width,
                               bottom=_BOTTOM / height, top=1 - _TOP / height,
                               wspace=_GAP / self._panel)
        if self._used:
            from matplotlib.transforms import Bbox

            for ax in self.axes:
                for artist in (*ax.lines, *ax.texts):
                    artist.remove()
                if ax.get_legend() is not None:
                    ax.get_legend().remove()
                ax.set_xscale("linear")
                ax.set_yscale("linear")
                ax.set_aspect("auto", adjustable="box")
                ax.set_prop_cycle(None)  # colours restart at C0
                ax.set_title("")
                ax.set_xlabel("")
                ax.set_ylabel("")
                # limits as on a new axes: no data yet, view (0, 1) until something is drawn
                ax.dataLim.set_points(Bbox.null().get_points())  # its own array: updated in place
                ax.ignore_existing_data_limits = True
                ax.set_xlim(0.0, 1.0, auto=True)
                ax.set_ylim(0.0, 1.0, auto=True)
        self._used = True
        return self.axes

    def _fits(self) -> bool:
        """Every drawn panel's labels, ticks and title inside the canvas, below the suptitle and
        clear of the next panel."""
        renderer = self.canvas.get_renderer()
        width = self.canvas.get_width_height()[0]
        top = self.figure._suptitle.get_window_extent(renderer).y0
        # axes, labels, titles and texts (a "diverged" mark can pass the right edge); lines and
        # legends stay inside the panels, and measuring them costs more than the rest
        boxes = [ax.get_tightbbox(renderer, bbox_extra_artists=ax.texts) for ax in self.axes]
        if any(box.x0 < 0 or box.y0 < 0 or box.x1 > width or box.y1 > top for box in boxes):
            return False
        return all(left.x1 <= right.x0 for left, right in itertools.pairwise(boxes))

    def save(self, path: Path) -> None:
        from matplotlib.image import imsave

        self.canvas.draw()
        if not self._fits():
            self.figure.tight_layout()
            self.canvas.draw()
        # zlib level 1: ~10 % larger files than the default 6, a third of its encoding time
        imsave(path, self.canvas.buffer_rgba(), format="png", dpi=DPI,
               pil_kwargs={"compress_level": 1})


_REUSED: dict[tuple[type, int, float], _Figure] = {}
PATH_HEIGHT, TIME_HEIGHT = 4.6, 3.6  # inches: the path figure, the figures over time


def _reused_figure(count: int, height: float = TIME_HEIGHT) -> _Figure:
    """The figure of `count` panels, `height` inches tall, this process draws those PNGs on,
    kept between `write_figures` calls (`paper` draws two cases; the worker of
    `viz.figure_process` warms them up before the first run ends). One per height: the Agg
    canvas makes a new renderer whenever its size changes, and a renderer's mathtext parser
    holds the parsed labels ("$e_x$", log tick labels: ~20 ms each to parse)."""
    key = (_Figure, count, height)
    if key not in _REUSED:
        _REUSED[key] = _Figure(count)
    return _REUSED[key]


def warm_up(count: int = 2) -> None:
    """Draw throw-away figures of `count` panels (the labels every run's figures have, a
    legend, a log axis): pays matplotlib's one-time set-up (fonts, the mathtext parser and
    its parses, tick objects) before any run's figures are due. The next `write_figures` call
    draws exactly what it would have drawn."""
    path = _reused_figure(count, PATH_HEIGHT)
    for ax in path.start("warm-up", PATH_HEIGHT):
        ax.plot([0.0, 1.0], [0.0, 1.0], "k--", lw=1, label="desired $x_d$")
        ax.plot([0.0, 1.0], [0.0, 1.0], lw=1, label="actual $x$")
        ax.set_xlabel("x (m)")
        ax.legend(fontsize=8, loc="upper right")
    path.canvas.draw()
    path._fits()
    figure = _reused_figure(count)
    for ax in figure.start("warm-up"):
        for axis in "xyz":
            ax.plot([0.0, 1.0], [0.5, 0.2], lw=1, label=f"$e_{axis}$")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("$x - x_d$ (m)")
        _set_title(ax, "ABTTC")
        ax.legend(fontsize=8)
    figure.canvas.draw()
    for ax in figure.start("warm-up"):
        ax.semilogy([0.0, 1.0], [1e-6, 1.0], lw=1)
        ax.set_ylabel("$|x - x_d|$ (m)")
    figure.canvas.draw()
    figure._fits()


_KEPT_PER_COLUMN = 10


def envelope(t: np.ndarray, y: np.ndarray, columns: int) -> np.ndarray:
    """The indices of the samples of a time signal that draw the same line at `columns` pixel
    columns across its time span: in each column the first and the last sample (which join it to
    its neighbours) and the smallest and the largest (its vertical extent), in time order. A
    40 s run logged every step at 1 kHz has 40,000 samples per signal for ~460 columns, and
    drawing them is half its figures' time. Every sample is kept when there are at most
    `_KEPT_PER_COLUMN` per column (the default 10 ms log: drawing them costs little, and the
    envelope's line, antialiased along other vertices, differs in ~1 % of the pixels), or when
    the signal is not finite (a gap that matplotlib draws as a break)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    count = len(t)
    span = t[-1] - t[0] if count else 0.0
    if (count <= _KEPT_PER_COLUMN * columns or not span > 0 or not np.all(np.isfinite(y))
            or not np.all(np.diff(t) >= 0)):
        return np.arange(count)
    column = np.minimum(((t - t[0]) * (columns / span)).astype(np.int64), columns - 1)
    first = np.flatnonzero(np.diff(column, prepend=-1))
    last = np.append(first[1:], count) - 1
    by_value = np.lexsort((y, column))  # per column, in increasing value
    return np.unique(np.concatenate([first, last, by_value[first], by_value[last]]))


def _set_title(ax, text: str) -> None:
    """A panel title at its usual place (y = 1). Given explicitly, matplotlib skips moving it
    clear of top-edge tick labels, which these panels do not have, and which costs a layout of
    every y tick label per panel."""
    ax.set_title(text, y=1.0)


def _label(name: str) -> str:
    return LABELS.get(name, name)


def _mark_divergence(ax, result) -> None:
    """A dotted line at the divergence time labelled "diverged", the label on the side of the
    line with more room: a run stopped by the divergence ends there, at the panel's right edge,
    where a label to the right of the line would leave the figure (and cost a second layout)."""
    if result.diverged and result.diverged_at is not None:
        ax.axvline(result.diverged_at, color="red", lw=0.8, ls=":")
        left, right = ax.get_xlim()
        late = result.diverged_at > 0.5 * (left + right)
        ax.text(result.diverged_at, ax.get_ylim()[1], "diverged " if late else " diverged",
                color="red", va="top", ha="right" if late else "left", fontsize=8)


def _path_axes(runs: dict) -> tuple[int, int]:
    """The two task axes along which the desired paths spread most (x, y for planar tasks)."""
    first = next(iter(runs.values()))
    if first.x_d.shape[1] <= 2:
        return 0, min(1, first.x_d.shape[1] - 1)
    spread = np.ptp(np.vstack([r.x_d for r in runs.values()]), axis=0)
    a, b = sorted(np.argsort(spread)[-2:])
    return int(a), int(b)


def write_figures(out_dir, runs: dict, truth=None, case: int | None = None,
                  parameter_names: dict | None = None, task_axes: str | None = None,
                  title: str | None = None) -> list[Path]:
    """Write path, tracking error, torque, estimates and Lyapunov PNGs into `out_dir`.

    runs: label -> SimulationResult (one or more, drawn side by side); truth: simulation.Truth
    (true theta_k, theta_d drawn dashed) or None; case: 1 or 2 for the paper (titles cite its
    figure numbers: 3-7 for case 1, 8-9 for case 2), None otherwise; task_axes: names of the
    task axes ("xy", "xyz", ...; default the first m of "xyz"); title: suffix for every title."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    fig_no = {"path": "3", "error": "4", "torque": "5", "kin": "6", "dyn": "7"}
    if case == 2:
        fig_no = {"path": "8", "error": "9", "torque": "5 (case 2)", "kin": "6 (case 2)",
                  "dyn": "7 (case 2)"}
    suffix = f" - case {case}" if case else (f" - {title}" if title else "")
    m = next(iter(runs.values())).x.shape[1]
    names = task_axes if task_axes and len(task_axes) == m else "xyz"[:m] if m <= 3 else None
    axis_names = list(names) if names else [str(i + 1) for i in range(m)]
    first_axis, second_axis = _path_axes(runs)

    path_figure, figure = _reused_figure(len(runs), PATH_HEIGHT), _reused_figure(len(runs))

    def over_time(plot, t, values, *args, **kwargs):
        """`plot(t, values, ...)` with the samples that draw the same line (`envelope`)."""
        kept = envelope(t, values, figure.columns)
        return plot(np.asarray(t)[kept], np.asarray(values)[kept], *args, **kwargs)

    def save(figure, name):
        path = out / name
        figure.save(path)
        written.append(path)

    # Fig. 3 / 8: path of the end effector
    axes = path_figure.start(f"Path of the end effector (cf. Fig. {fig_no['path']}){suffix}",
                             PATH_HEIGHT)
    for ax, (name, r) in zip(axes, runs.items()):
        i, j = first_axis, second_axis
        ax.plot(r.x_d[:, i], r.x_d[:, j], "k--", lw=1, label="desired $x_d$")
        ax.plot(r.x[:, i], r.x[:, j], lw=1, label="actual $x$")
        ax.plot(r.x[:1, i], r.x[:1, j], "o", ms=4, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{axis_names[i]} (m)")
        ax.set_ylabel(f"{axis_names[j]} (m)")
        _set_title(ax, _label(name) + (" (diverged)" if r.diverged else ""))
        ax.legend(fontsize=8, loc="upper right")
    save(path_figure, "path.png")

    # Fig. 4 / 9: tracking error
    axes = figure.start(f"End-effector tracking error (cf. Fig. {fig_no['error']}){suffix}")
    for ax, (name, r) in zip(axes, runs.items()):
        z1 = r.x - r.x_d
        for i, axis in enumerate(axis_names):
            over_time(ax.plot, r.t, z1[:, i], lw=1, label=f"$e_{axis}$")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("$x - x_d$ (m)")
        _set_title(ax, _label(name))
        ax.legend(fontsize=8)
        _mark_divergence(ax, r)
    save(figure, "tracking_error.png")

    def log_scale_figure(heading, values_of, ylabel, levels, filename):
        """One semilog panel per run of a non-negative error signal, with reference levels
        ((value, line style) pairs)."""
        axes = figure.start(f"{heading}, log scale{suffix}")
        for ax, (name, r) in zip(axes, runs.items()):
            values = values_of(r)
            if values is not None:
                over_time(ax.semilogy, r.t, np.maximum(np.asarray(values), 1e-12), lw=1)
            for level, style in levels:
                ax.axhline(level, color="grey", lw=0.6, ls=style)
            ax.set_xlabel("t (s)")
            ax.set_ylabel(ylabel)
            _set_title(ax, _label(name))
            _mark_divergence(ax, r)
        save(figure, filename)

    # Zoom on the second half (the paper amplifies Fig. 9 to read the 0.005 error)
    log_scale_figure("Tracking error norm", lambda r: r.error, "$|x - x_d|$ (m)",
                     ((0.01, "--"), (0.001, ":")), "tracking_error_norm.png")

    # Fig. 5: control torque
    axes = figure.start(f"Control torque (cf. Fig. {fig_no['torque']}){suffix}")
    for ax, (name, r) in zip(axes, runs.items()):
        for j in range(r.tau.shape[1]):
            over_time(ax.plot, r.t, r.tau[:, j], lw=0.8, label=f"$\\tau_{{{j}}}$")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("torque (N m)")
        _set_title(ax, _label(name))
        ax.legend(fontsize=8)
        _mark_divergence(ax, r)
    save(figure, "torque.png")

    # Figs. 6-7: parameter estimates, true values dashed
    for key, true_key, heading, fname, fig_key in (
        ("theta_k_hat", "theta_k", "Kinematic parameter estimates", "kinematic_estimates.png", "kin"),
        ("theta_d_hat", "theta_d", "Dynamic parameter estimates", "dynamic_estimates.png", "dyn"),
    ):
        axes = figure.start(f"{heading} (cf. Fig. {fig_no[fig_key]}; true dashed){suffix}")
        for ax, (name, r) in zip(axes, runs.items()):
            values = getattr(r, key)
            labels = (parameter_names or {}).get(true_key)
            for i in range(values.shape[1]):
                label = labels[i] if labels and i < len(labels) else f"{i + 1}"
                line, = over_time(ax.plot, r.t, values[:, i], lw=1, label=label)
                if truth is not None:
                    true_values = np.asarray(getattr(truth, true_key))
                    ax.axhline(true_values[i], color=line.get_color(), lw=0.8, ls="--")
            ax.set_xlabel("t (s)")
            _set_title(ax, _label(name))
            if values.shape[1] <= 12:
                ax.legend(fontsize=7, ncol=2)
            _mark_divergence(ax, r)
        save(figure, fname)

    # Pose tasks: the orientation error angle (the error keys above are position)
    if any("orientation_error" in r.extras for r in runs.values()):
        log_scale_figure("Orientation error angle", lambda r: r.extras.get("orientation_error"),
                         "angle of $R R_d^T$ (rad)", ((0.002, ":"),), "orientation_error.png")

    # Lyapunov function (where the truth was known)
    if any(r.lyapunov is not None for r in runs.values()):
        axes = figure.start(f"Lyapunov function (ABTTC: V2, AJAC: V){suffix}")
        for ax, (name, r) in zip(axes, runs.items()):
            if r.lyapunov is not None:
                over_time(ax.plot, r.t, r.lyapunov, lw=1)
            ax.set_xlabel("t (s)")
            _set_title(ax, _label(name))
            _mark_divergence(ax, r)
        save(figure, "lyapunov.png")
    return written
