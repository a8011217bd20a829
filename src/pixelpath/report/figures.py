"""Figures of a run (matplotlib, Agg backend; only reads results)."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pixelpath.errors import OutputError
from pixelpath.io.atomic import atomic_write_bytes
from pixelpath.report.metrics import CONVERGED_PX

if TYPE_CHECKING:
    from pixelpath.sim.result import RunResult, Trace

__all__ = ["FigureWorker", "write_figures"]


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


def _robots(result: RunResult) -> list[tuple[str, Trace, str, Any]]:
    """Per robot: its name, its rows, its colour and its setup (in the scenario's order)."""
    tr = result.trace
    out = []
    for i, setup in enumerate(result.scenario.robots):
        name = str(setup.name)
        rows = tr.for_robot(name) if len(tr.robots) > 1 else tr
        out.append((name, rows, _PALETTE[i % len(_PALETTE)], setup))
    return out


def _mark_interventions(ax: Any, x: Any, y: Any, tr: Trace, colour: str, labelled: bool) -> bool:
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


def path_figure(result: RunResult, path: Path) -> None:
    """The image plane (v down): image border, obstacles, each robot's reference dashed and its
    track solid in its own colour, start and end marked."""
    plt = _plt()
    s = result.scenario
    w, h = s.width_px, s.height_px
    # the axes keep the image's aspect; the legend sits in the right margin
    left, right, bottom, top, width_in = 0.07, 0.80, 0.09, 0.93, 10.5
    height_in = (right - left) * width_in * (1.04 * h / w) / (top - bottom)
    fig, ax = plt.subplots(figsize=(width_in, height_in))
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top)
    ax.plot(
        [-0.5, w - 0.5, w - 0.5, -0.5, -0.5],
        [-0.5, -0.5, h - 0.5, h - 0.5, -0.5],
        color="0.3",
        lw=1.0,
        label="image border",
    )
    for i, poly in enumerate(s.obstacles):
        ax.fill(
            poly[:, 0],
            poly[:, 1],
            color="0.55",
            alpha=0.6,
            lw=0,
            label="obstacles" if i == 0 else None,
        )
    robots = _robots(result)
    many = len(robots) > 1
    marked = False
    for k, (name, tr, colour, setup) in enumerate(robots):
        ref_colour = colour if many else "tab:blue"
        if setup.path is not None:
            ref = setup.path.point(np.linspace(0.0, setup.path.s_max, 2000))
            wp = setup.path.waypoints_px
            ax.plot(
                ref[:, 0],
                ref[:, 1],
                "--",
                color=ref_colour,
                lw=1.4,
                label=None if many else "path",
                zorder=3,
            )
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
        else:
            ref = setup.reference.sample()
            ax.plot(
                ref[:, 0],
                ref[:, 1],
                "--",
                color=ref_colour,
                lw=1.4,
                label=None if many else "reference",
                zorder=3,
            )
        status = result.statuses.get(name, result.status)
        ax.plot(
            tr["u_px"],
            tr["v_px"],
            "-",
            color=colour,
            lw=1.2,
            label=f"{name}: {status}" if many else "robot",
        )
        ax.plot(
            tr["u_px"][0], tr["v_px"][0], "o", color=colour, ms=7, label=None if many else "start"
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
    ax.set_xlim(-0.5 - 0.02 * w, w - 0.5 + 0.02 * w)
    ax.set_ylim(h - 0.5 + 0.02 * h, -0.5 - 0.02 * h)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title(f"Image plane — status: {result.status}", y=1.0)  # y: no title auto-layout
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    _save(fig, path)
    plt.close(fig)


def speeds_figure(result: RunResult, path: Path) -> None:
    plt = _plt()
    robots = _robots(result)
    many = len(robots) > 1
    marked = False
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.09, top=0.94, hspace=0.12)
    for name, tr, colour, _ in robots:
        t = tr["t_s"]
        a1.step(
            t, tr["speed_mps"], where="post", color=colour if many else "tab:blue", lw=1, label=name
        )
        a2.step(t, tr["turn_radps"], where="post", color=colour if many else "tab:green", lw=1)
        marked = _mark_interventions(a1, t, tr["speed_mps"], tr, colour, marked)
    rob = robots[0][3].config
    a1.axhline(rob.max_speed_mps, ls=":", color="0.4", lw=1)
    for y in (-rob.max_turn_radps, rob.max_turn_radps):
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


def error_figure(result: RunResult, path: Path, *, label: str = "image error") -> None:
    plt = _plt()
    robots = _robots(result)
    many = len(robots) > 1
    fig, ax = plt.subplots(figsize=(9, 4))
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.13, top=0.91)
    for name, tr, colour, _ in robots:
        err = np.maximum(tr["error_px"], 1e-3)
        ax.semilogy(tr["t_s"], err, color=colour, lw=1, label=name if many else None)
    ax.axhline(CONVERGED_PX, ls="--", color="0.4", lw=1, label=f"{CONVERGED_PX:g} px")
    if not many:
        conv = result.metrics.get("convergence_time_s")
        if conv is not None:
            ax.axvline(conv, ls=":", color="tab:blue", lw=1, label=f"converged at {conv:.1f} s")
        arrival = result.metrics.get("arrival_time_s")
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


def write_figures(result: RunResult, out_dir: Path) -> list[Path]:
    paths = [out_dir / "path.png", out_dir / "speeds.png", out_dir / "error.png"]
    path_figure(result, paths[0])
    speeds_figure(result, paths[1])
    paths_only = all(r.path is not None for r in result.scenario.robots)
    label = "cross-track error" if paths_only else "image error"
    error_figure(result, paths[2], label=label)
    return paths


class FigureWorker:
    """Draws a run's figures in a forked process, so that importing matplotlib and drawing overlap
    with the simulation and the writing of the other files (two cores instead of one).

    Create it first thing; :meth:`start` hands it the result, :meth:`finish` waits for the files;
    :meth:`close` always. Where ``fork`` is not available the figures are drawn in this process.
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
        else:
            self._conn.send((result, str(out_dir)))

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
        if self._proc is not None:
            if self._proc.is_alive():
                self._proc.kill()  # nothing of its own to clean: the staging folder is the parent's
            self._proc.join(timeout=2)
            self._conn.close()
            self._proc = self._conn = None


def _serve_figures(conn: Any) -> None:
    """The drawing process: import matplotlib at once, then draw the one result it is sent."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler: a plain exit
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    try:
        import matplotlib.figure  # noqa: F401  (warm: the import is most of the first figure)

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
            conn.send(("error", f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__))
