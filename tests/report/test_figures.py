"""The figures and their drawing process (``pixelpath.report.figures``)."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from pixelpath.errors import OutputError
from pixelpath.report import figures
from pixelpath.report.figures import FigureData, FigureWorker, write_figures
from pixelpath.scenario import parse_scenario
from pixelpath.sim.world import simulate

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def result() -> object:
    scenario = parse_scenario(
        {
            "reference": {
                "kind": "waypoints",
                "waypoints_px": [[300, 400], [600, 350], [900, 420]],
            },
            "run": {"duration_s": 3},
        },
        "short",
    )
    return simulate(scenario)


def test_figure_data_pickles_to_the_same_figures(result: object, tmp_path: Path) -> None:
    data = pickle.loads(pickle.dumps(FigureData.of(result)))  # type: ignore[arg-type]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = write_figures(result, tmp_path / "a")  # type: ignore[arg-type]
    b = write_figures(data, tmp_path / "b")
    assert [p.name for p in a] == [p.name for p in b] == ["path.png", "speeds.png", "error.png"]
    for pa, pb in zip(a, b, strict=True):
        assert pa.read_bytes() == pb.read_bytes()
        assert pa.read_bytes().startswith(PNG)


def test_the_worker_draws_on_two_processes(result: object, tmp_path: Path) -> None:
    worker = FigureWorker()
    try:
        worker.start(result, tmp_path)  # type: ignore[arg-type]
        paths = worker.finish()
    finally:
        worker.close()
    assert sorted(p.name for p in paths) == ["error.png", "path.png", "speeds.png"]
    assert all(p.read_bytes().startswith(PNG) for p in paths)


def test_a_failure_in_the_forked_copy_is_reported(
    result: object, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*args: object, **kwargs: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(figures, "error_figure", broken)  # drawn by the forked copy
    worker = FigureWorker()
    try:
        worker.start(result, tmp_path)  # type: ignore[arg-type]
        with pytest.raises(OutputError, match="No space left on device"):
            worker.finish()
    finally:
        worker.close()
    assert (tmp_path / "path.png").exists()  # the other two were drawn beside it
