"""Figures of a run (matplotlib, Agg backend; only reads results)."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pixelpath._types import FloatArray
from pixelpath.errors import OutputError
from pixelpath.io.atomic import atomic_write_bytes
from pixelpath.report.metrics import CONVERGED_PX

if TYPE_CHECKING:
    from pixelpath.sim.result import RunResult

__all__ = ["FigureData", "FigureWorker", "RobotFigureData", "write_figures"]

_Job = tuple["Callable[[FigureData, Path], None]", Path]


class _Figures:
    """Figures without pyplot (no global state, no GUI backend, faster to import)."""

    @staticmethod
    def subplots(*args: Any, figsize: tuple[float, float], **kwargs: Any) -> tuple[Any, Any]:
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize)
        return fig, fig.subplots(*args, **kwargs)

    @staticmethod
    def close(fig: Any) -> None:
        del fig  # nothing global to release


def _plt() -> _Figures:
    return _Figures()


def _save(fig: Any, path: Path) -> None:
    buf = io.BytesIO()
    # a fixed layout (each figure sets its margins): a "tight" bounding box would draw every
    # figure twice, which was most of the time a run spent on its figures
    fig.savefig(buf, format="png", dpi=110, pil_kwargs={"compress_level": 1})
    atomic_write_bytes(path, buf.getvalue())


_PALETTE = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown")
#: the trace columns the figures read
_COLUMNS = ("t_s", "u_px", "v_px", "speed_mps", "turn_radps", "error_px")


@dataclass(frozen=True, slots=True)
class RobotFigureData:
    """One robot's part of :class:`FigureData`.

    columns : the trace columns ``t_s, u_px, v_px, speed_mps, turn_radps, error_px``, (K,) each;
    reference_px (M, 2) : its path or curve, sampled; waypoints_px (W, 2) : a path's waypoints
    (None for a timed curve).
    """

    name: str
    colour: str
    status: str
    columns: dict[str, FloatArray]
    reference_px: FloatArray
    waypoints_px: FloatArray | None
    handoffs_px: FloatArray | None = None  # camera network: where it changed camera (H, 2)

    def __getitem__(self, column: str) -> FloatArray:
        return self.columns[column]


@dataclass(frozen=True, slots=True)
class FigureData:
    """What the figures read of a run: plain numbers and arrays (pickled with numpy alone, so the
    drawing process needs to import nothing of the simulator to receive it).

    The speed and turn limits drawn are the first robot's; the convergence and arrival times are
    the run's metrics (None when the run has none).
    """

    width_px: int
    height_px: int
    obstacles: tuple[FloatArray, ...]
    robots: tuple[RobotFigureData, ...]
    status: str
    paths_only: bool
    max_speed_mps: float
    max_turn_radps: float
    convergence_time_s: float | None
    arrival_time_s: float | None
    # a camera network: every camera's image border in the first robot's home image
    outlines: tuple[tuple[str, FloatArray], ...] = ()

    @classmethod
    def of(cls, result: RunResult) -> FigureData:
        """The figure data of ``result`` (its robots in the scenario's order)."""
        s = result.scenario
        tr = result.trace
        robots = []
        for i, setup in enumerate(s.robots):
            name = str(setup.name)
            rows = tr.for_robot(name) if len(tr.robots) > 1 else tr
            if setup.path is not None:
                ref = setup.path.point(np.linspace(0.0, setup.path.s_max, 2000))
                waypoints = np.array(setup.path.waypoints_px, dtype=np.float64)
            else:
                assert setup.reference is not None  # a robot has a path or a timed reference
                ref, waypoints = setup.reference.sample(), None
            handoffs = None
            cams = rows.camera
            if len(cams) == len(rows) and len(cams) > 1:
                at = np.flatnonzero(cams[1:] != cams[:-1]) + 1
                handoffs = np.stack([rows["u_px"][at], rows["v_px"][at]], axis=-1)
            robots.append(
                RobotFigureData(
                    name,
                    _PALETTE[i % len(_PALETTE)],
                    str(result.statuses.get(name, result.status)),
                    {
                        c: np.array(rows[c], dtype=np.float64)
                        for c in (*_COLUMNS, "safety_correction")
                        if c in _COLUMNS or c in rows.columns
                    },
                    np.array(ref, dtype=np.float64),
                    waypoints,
                    handoffs,
                )
            )
        config = s.robots[0].config
        metrics = result.metrics

        def number(key: str) -> float | None:
            value = metrics.get(key)
            return None if value is None else float(value)

        return cls(
            int(s.width_px),
            int(s.height_px),
            tuple(np.array(poly, dtype=np.float64) for poly in s.obstacles),
            tuple(robots),
            str(result.status),
            all(r.path is not None for r in s.robots),
            float(config.max_speed_mps),
            float(config.max_turn_radps),
            number("convergence_time_s"),
            number("arrival_time_s"),
            _view_outlines(result),
        )


def _view_outlines(result: RunResult) -> tuple[tuple[str, FloatArray], ...]:
    """With a camera network: each camera's image border in the first robot's home image."""
    s = result.scenario
    net = s.network
    if net is None or not s.robots or s.robots[0].camera is None:
        return ()
    home = net.camera(s.robots[0].camera)
    out = []
    t = np.linspace(0.0, 1.0, 50)
    for c in net.cameras:
        w, h = c.width_px - 0.5, c.height_px - 0.5
        u = np.concatenate(
            [-0.5 + (w + 0.5) * t, np.full(50, w), w - (w + 0.5) * t, np.full(50, -0.5)]
        )
        v = np.concatenate(
            [np.full(50, -0.5), -0.5 + (h + 0.5) * t, np.full(50, h), h - (h + 0.5) * t]
        )
        floor = c.ground_to_image.inverse.apply(np.stack([u, v], axis=-1))
        out.append((c.name, np.asarray(home.ground_to_image.apply(floor), dtype=np.float64)))
    return tuple(out)


def _mark_interventions(
    ax: Any, x: Any, y: Any, tr: RobotFigureData, colour: str, labelled: bool
) -> bool:
    """Mark the frames in which the safety filter changed the robot's command (the trace's
    ``safety_correction`` column, docs/safety.md); returns whether the legend entry exists now."""
    if "safety_correction" not in tr.columns:
        return labelled
    on = tr["safety_correction"] > 0
    if not on.any():
        return labelled
    ax.plot(
        np.asarray(x)[on],
        np.asarray(y)[on],
        ".",
        color=colour,
        ms=3,
        mec="k",
        mew=0.3,
        alpha=0.7,
        label=None if labelled else "safety filter intervened",
        zorder=5,
    )
    return True


def _data(result: RunResult | FigureData) -> FigureData:
    return result if isinstance(result, FigureData) else FigureData.of(result)


def path_figure(result: RunResult | FigureData, path: Path) -> None:
    """The image plane (v down): image border, obstacles, each robot's reference dashed and its
    track solid in its own colour, start and end marked."""
    plt = _plt()
    d = _data(result)
    w, h = d.width_px, d.height_px
    (u0, v0), (u1, v1) = (-0.5, -0.5), (w - 0.5, h - 0.5)
    if d.outlines:  # a camera network: the axes cover every view
        every = np.concatenate([o for _, o in d.outlines])
        (u0, v0), (u1, v1) = every.min(axis=0), every.max(axis=0)
    w_ax, h_ax = u1 - u0, v1 - v0
    # the axes keep the image's aspect; the legend sits in the right margin
    left, right, bottom, top, width_in = 0.07, 0.80, 0.09, 0.93, 10.5
    height_in = (right - left) * width_in * (1.04 * h_ax / w_ax) / (top - bottom)
    fig, ax = plt.subplots(figsize=(width_in, max(height_in, 3.2)))
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top)
    if not d.outlines:
        ax.plot(
            [-0.5, w - 0.5, w - 0.5, -0.5, -0.5],
            [-0.5, -0.5, h - 0.5, h - 0.5, -0.5],
            color="0.3",
            lw=1.0,
            label="image border",
        )
    for k, (name, o) in enumerate(d.outlines):
        ax.plot(
            o[:, 0],
            o[:, 1],
            color="0.3",
            lw=1.0,
            ls="-" if k == 0 else ":",
            label="camera views" if k == 0 else None,
        )
        ax.annotate(name, o[0], xytext=(4, 4), textcoords="offset points", fontsize=8, color="0.3")
    for i, poly in enumerate(d.obstacles):
        ax.fill(
            poly[:, 0],
            poly[:, 1],
            color="0.55",
            alpha=0.6,
            lw=0,
            label="obstacles" if i == 0 else None,
        )
    many = len(d.robots) > 1
    marked = False
    for k, tr in enumerate(d.robots):
        colour = tr.colour
        ref_colour = colour if many else "tab:blue"
        ref = tr.reference_px
        ax.plot(
            ref[:, 0],
            ref[:, 1],
            "--",
            color=ref_colour,
            lw=1.4,
            label=None if many else ("path" if tr.waypoints_px is not None else "reference"),
            zorder=3,
        )
        if tr.waypoints_px is not None:
            wp = tr.waypoints_px
            ax.plot(
                wp[:, 0],
                wp[:, 1],
                "x",
                color="k",
                ms=8,
                mew=2,
                label="waypoints" if k == 0 else None,
                zorder=4,
            )
        status = tr.status
        ax.plot(
            tr["u_px"],
            tr["v_px"],
            "-",
            color=colour,
            lw=1.2,
            label=f"{tr.name}: {status}" if many else "robot",
        )
        ax.plot(
            tr["u_px"][0], tr["v_px"][0], "o", color=colour, ms=7, label=None if many else "start"
        )
        if tr.handoffs_px is not None and len(tr.handoffs_px):
            ax.plot(
                tr.handoffs_px[:, 0],
                tr.handoffs_px[:, 1],
                "D",
                color="k",
                mfc="gold",
                ms=7,
                label="hand-off" if k == 0 else None,
                zorder=5,
            )
        marked = _mark_interventions(ax, tr["u_px"], tr["v_px"], tr, colour, marked)
        end_label = "arrival" if status == "arrived" else "end"
        ax.plot(
            tr["u_px"][-1],
            tr["v_px"][-1],
            "s",
            color=colour,
            ms=8,
            mfc="none",
            mew=1.5,
            label=None if many else end_label,
        )
    ax.set_xlim(u0 - 0.02 * w_ax, u1 + 0.02 * w_ax)
    ax.set_ylim(v1 + 0.02 * h_ax, v0 - 0.02 * h_ax)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title(f"Image plane — status: {d.status}", y=1.0)  # y: no title auto-layout
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    _save(fig, path)
    plt.close(fig)


def speeds_figure(result: RunResult | FigureData, path: Path) -> None:
    """Commanded speed and turn rate of every robot over time, with the first robot's limits."""
    plt = _plt()
    d = _data(result)
    many = len(d.robots) > 1
    marked = False
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.09, top=0.94, hspace=0.12)
    for tr in d.robots:
        t = tr["t_s"]
        colour = tr.colour
        a1.step(
            t,
            tr["speed_mps"],
            where="post",
            color=colour if many else "tab:blue",
            lw=1,
            label=tr.name,
        )
        a2.step(t, tr["turn_radps"], where="post", color=colour if many else "tab:green", lw=1)
        marked = _mark_interventions(a1, t, tr["speed_mps"], tr, colour, marked)
    a1.axhline(d.max_speed_mps, ls=":", color="0.4", lw=1)
    for y in (-d.max_turn_radps, d.max_turn_radps):
        a2.axhline(y, ls=":", color="0.4", lw=1)
    a1.set_ylabel("speed [m/s]")
    a1.set_title("Commanded forward speed and turn rate", y=1.0)
    a2.set_ylabel("turn rate [rad/s]")
    a2.set_xlabel("t [s]")
    if many or marked:
        a1.legend(fontsize=8, loc="upper right")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    _save(fig, path)
    plt.close(fig)


def error_figure(result: RunResult | FigureData, path: Path, *, label: str = "image error") -> None:
    """Every robot's tracking error over time (log scale), with convergence and arrival marked."""
    plt = _plt()
    d = _data(result)
    many = len(d.robots) > 1
    fig, ax = plt.subplots(figsize=(9, 4))
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.13, top=0.91)
    for tr in d.robots:
        err = np.maximum(tr["error_px"], 1e-3)
        ax.semilogy(tr["t_s"], err, color=tr.colour, lw=1, label=tr.name if many else None)
    ax.axhline(CONVERGED_PX, ls="--", color="0.4", lw=1, label=f"{CONVERGED_PX:g} px")
    if not many:
        conv = d.convergence_time_s
        if conv is not None:
            ax.axvline(conv, ls=":", color="tab:blue", lw=1, label=f"converged at {conv:.1f} s")
        arrival = d.arrival_time_s
        if arrival is not None:
            ax.axvline(
                arrival, ls="-.", color="tab:green", lw=1, label=f"arrived at {arrival:.1f} s"
            )
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{label} [px]")
    ax.set_title(f"{label.capitalize()} over time", y=1.0)
    ax.grid(alpha=0.3)  # major lines only: minor log ticks cost more than they show
    ax.legend(fontsize=8)
    _save(fig, path)
    plt.close(fig)


def write_figures(result: RunResult | FigureData, out_dir: Path) -> list[Path]:
    """Draw ``path.png``, ``speeds.png`` and ``error.png`` of ``result`` into ``out_dir``."""
    data = _data(result)
    paths = [out_dir / "path.png", out_dir / "speeds.png", out_dir / "error.png"]
    label = "cross-track error" if data.paths_only else "image error"

    def error(data: FigureData, path: Path) -> None:
        error_figure(data, path, label=label)

    jobs: list[_Job] = [
        (path_figure, paths[0]),
        (speeds_figure, paths[1]),
        (error, paths[2]),
    ]
    if _SPLIT:  # the drawing process: the error figure in a forked copy, the others here
        _draw_forked(data, jobs[:2], jobs[2:])
    else:
        for draw, path in jobs:
            draw(data, path)
    return paths


#: True only in the drawing process of :class:`FigureWorker` (single-threaded, so it may fork)
_SPLIT = False


class _DrawingFailed(Exception):
    """The forked copy of the drawing process could not draw its figures (the message says why)."""


def _describe(exc: BaseException) -> str:
    if isinstance(exc, _DrawingFailed):
        return str(exc)
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _draw_forked(data: FigureData, own: list[_Job], forked: list[_Job]) -> None:
    """Draw ``own`` here and ``forked`` in a forked copy of this process, at the same time.

    The copy shares the imported matplotlib, its fonts and ``data`` (no pickling); it reports a
    failure through a pipe and its exit status.
    """
    import os

    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the copy: draw, report, and leave without running any cleanup of the parent's
        code = 0
        try:
            os.close(read_fd)
            for draw, path in forked:
                draw(data, path)
        except BaseException as exc:
            code = 1
            with contextlib.suppress(Exception):
                os.write(write_fd, _describe(exc).encode()[:4000])
        finally:
            os._exit(code)
    os.close(write_fd)
    try:
        for draw, path in own:
            draw(data, path)
    finally:
        with open(read_fd, "rb") as pipe:
            message = pipe.read().decode(errors="replace")
        _, status = os.waitpid(pid, 0)
    if status != 0:
        raise _DrawingFailed(message or f"the drawing process failed (status {status})")


def _warm_up() -> None:
    """Draw a small throw-away figure: loads the fonts, the mathtext parser (log-axis labels), the
    Agg renderer and the PNG encoder, so that the first real figure does not pay for them."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2.0, 1.5))
    ax = fig.subplots()
    ax.semilogy([0.0, 1.0], [1e-3, 1e2], label="warm")
    ax.set_title("warm")
    ax.legend(fontsize=8)
    fig.savefig(io.BytesIO(), format="png", dpi=40, pil_kwargs={"compress_level": 1})


class FigureWorker:
    """Draws a run's figures in a forked process, so that importing matplotlib and drawing overlap
    with the simulation and the writing of the other files (two cores instead of one).

    The process imports matplotlib and draws a throw-away figure while the simulation runs (fonts,
    mathtext, Agg and PNG set up); given the result, it draws the error figure in a forked copy of
    itself and the other two at the same time (``docs/architecture.md``).

    Create it first thing; :meth:`start` hands it the result, :meth:`finish` waits for the files;
    :meth:`close` always. It is sent the result's :class:`FigureData` (numbers only), so it
    imports nothing of the simulator to receive it. Where ``fork`` is not available the figures
    are drawn in this process.
    """

    def __init__(self) -> None:
        import multiprocessing as mp

        self._conn: Any = None
        self._proc: Any = None
        self._pending: tuple[RunResult, Path] | None = None
        try:
            ctx = mp.get_context("fork")
        except ValueError:  # no fork on this platform: draw in-process
            return
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_serve_figures, args=(child,), daemon=True)
        proc.start()
        child.close()
        self._conn, self._proc = parent, proc

    def start(self, result: RunResult, out_dir: Path) -> None:
        """Begin drawing ``result``'s figures into ``out_dir``."""
        if self._conn is None:
            self._pending = (result, out_dir)
        else:  # numbers only: the drawing process needs no simulator module to unpickle them
            self._conn.send((FigureData.of(result), str(out_dir)))

    def finish(self) -> list[Path]:
        """Wait for the figures; their paths. :class:`OutputError` if drawing or writing failed."""
        if self._conn is None:
            assert self._pending is not None
            return write_figures(*self._pending)
        try:
            status, payload = self._conn.recv()
        except EOFError:
            raise OutputError("figures: the drawing process ended without writing them") from None
        if status != "ok":
            raise OutputError(f"figures: cannot write them: {payload}")
        return [Path(p) for p in payload]

    def close(self) -> None:
        """Stop the drawing process (at once if it is still waiting or drawing)."""
        import os
        import signal

        if self._proc is not None:
            if self._proc.is_alive():
                # nothing of its own to clean: the staging folder is the parent's. Its process
                # group holds its forked copy too, if it is drawing.
                try:
                    os.killpg(self._proc.pid, signal.SIGKILL)
                except OSError:  # not its own group yet (or already gone)
                    self._proc.kill()
            self._proc.join(timeout=2)
            self._conn.close()
            self._proc = self._conn = None


def _serve_figures(conn: Any) -> None:
    """The drawing process: import matplotlib and warm it up at once, then draw the one result it
    is sent (on two cores: :func:`write_figures` forks a copy for one of the figures)."""
    import os
    import signal

    global _SPLIT

    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler: a plain exit
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    with contextlib.suppress(OSError):  # its own process group: close() kills it with its copy
        os.setpgid(0, 0)
    _SPLIT = True
    try:
        import matplotlib.figure  # noqa: F401  (the import is most of the first figure)

        with contextlib.suppress(Exception):  # a failure here shows when the real figures are drawn
            _warm_up()  # while the parent simulates: the first drawing's setup
        message = conn.recv()
        if message is None:
            return
        result, folder = message
        paths = write_figures(result, Path(folder))
        conn.send(("ok", [str(p) for p in paths]))
    except EOFError:  # the parent went away
        return
    except BaseException as exc:  # report it to the parent, which turns it into one line
        with contextlib.suppress(Exception):
            conn.send(("error", _describe(exc)))
