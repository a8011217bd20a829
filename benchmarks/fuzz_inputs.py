"""Fuzz the command line with hostile inputs (issue 9 §1, §2, §5) and count what happens.

    python benchmarks/fuzz_inputs.py [--inputs 1000] [--seed 0] [--json out.json]

Each input is one ``pixelpath`` invocation, run in-process through :func:`pixelpath.cli.main`:

* ``sim`` with a built-in example in which one value is replaced by a hostile one (0, ±1e308,
  1e-300, subnormals, huge integers, strings, booleans, lists, NaN, inf, very long strings, deep
  nesting), with a 2 s run;
* ``calibrate motion`` on a valid simulated track whose CSV is mutated (a cell replaced by hostile
  text, random bytes, UTF-16, most detections dropped, ``t_s`` scaled), or with hostile flags;
* ``calibrate points`` likewise.

Counted: exit codes; tracebacks (must be 0); hangs (an input over a minute, must be 0); partial
outputs (temporary files left, or an output folder left by a failed run, must be 0); error output
that is not one line or longer than 300 characters (must be 0); numpy warnings on stderr (must be
0); for ``sim`` runs that exit 0, commands in ``trace.csv`` that are non-finite or over the robot's
limits (must be 0).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import math
import random
import tempfile
import time
import tomllib
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from pixelpath.cli import main as cli_main
from pixelpath.scenario import example_text

HOSTILE_NUMBERS: list[Any] = [
    0,
    -1,
    0.0,
    -1.0,
    1e308,
    -1e308,
    1e-300,
    5e-324,
    1e6,
    1e20,
    2**70,
    math.nan,
    math.inf,
    -math.inf,
    "x" * 100_000,
    "1",
    True,
    [],
    [1e308, 1e308],
    {"a": 1},
]
HOSTILE_CELLS = [
    "",
    "nan",
    "inf",
    "1e300",
    "-1e300",
    "1_0",
    "１２",
    "+7",
    "0x1f",
    "x" * 200_000,
    "1e-320",
    "9" * 40,
    " ",
    "\x00",
    "1,2",
]


FLOATS = [
    0.0,
    -1.0,
    1e308,
    -1e308,
    1e-300,
    5e-324,
    1e6,
    1e20,
    1e-9,
    1e9,
    3600.0,
    math.nan,
    math.inf,
    -math.inf,
    1e-3,
    1e4,
]
INTS = [0, -1, 1, 2**62, 10**20, 100_000, 16385]


def _hostile_like(rng: random.Random, current: Any) -> Any:
    """Mostly a hostile value of the same type (to reach the numerics), sometimes of any type."""
    if rng.random() < 0.2:
        return rng.choice(HOSTILE_NUMBERS)
    if isinstance(current, bool):
        return rng.choice(HOSTILE_NUMBERS)
    if isinstance(current, float):
        return rng.choice(FLOATS)
    if isinstance(current, int):
        return rng.choice(INTS)
    if isinstance(current, list) and current:
        out = [list(x) if isinstance(x, list) else x for x in current]
        i = rng.randrange(len(out))
        if isinstance(out[i], list) and out[i]:
            out[i][rng.randrange(len(out[i]))] = rng.choice(FLOATS)
        else:
            out[i] = rng.choice(FLOATS)
        return out
    return rng.choice(HOSTILE_NUMBERS)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def _dump(doc: dict[str, Any]) -> str:
    lines: list[str] = []
    scalars = {k: v for k, v in doc.items() if not isinstance(v, dict)}
    for k, v in scalars.items():
        lines.append(f"{k} = {_toml_value(v)}")
    for table, body in doc.items():
        if not isinstance(body, dict):
            continue
        lines.append(f"[{table}]")
        for k, v in body.items():
            lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def _scenario_input(rng: random.Random, folder: Path) -> list[str]:
    name = rng.choice(["circle", "waypoints", "ellipse", "figure8"])
    doc = tomllib.loads(example_text(name))
    doc.setdefault("run", {})["duration_s"] = 2.0
    if rng.random() < 0.05:
        text = "a = " + "[" * 3000 + "]" * 3000 + "\n"
    else:
        tables = [t for t, body in doc.items() if isinstance(body, dict)]
        table = rng.choice(tables)
        keys = [*doc[table], "unknown_key"]
        if table == "run":
            keys.append("seed")
        key = rng.choice(keys)
        if key == "kind" and rng.random() < 0.7:
            key = rng.choice(keys)
        doc[table][key] = _hostile_like(rng, doc[table].get(key))
        text = _dump(doc)
    path = folder / "s.toml"
    path.write_text(text, encoding="utf-8")
    return ["sim", str(path), "--out", str(folder / "out"), "--quiet"]


def _track_rows(seed: int) -> list[list[str]]:
    from pixelpath.calibration import excitation_manoeuvre
    from pixelpath.geometry import PinholeCamera
    from pixelpath.kinematics import integrate_commands

    cam = PinholeCamera(1280, 720, 1000.0, 3.0, tilt_deg=25.0, yaw_deg=10.0)
    g2i = cam.ground_to_image
    man = excitation_manoeuvre(
        free_radius_m=1.0,
        max_speed_mps=0.3,
        max_turn_radps=1.5,
        max_accel_mps2=1.0,
        duration_s=20.0,
    )
    start = g2i.inverse.apply(np.array([639.5, 359.5]))
    poses = integrate_commands(
        np.array([start[0], start[1], 0.3]),
        man.speed_mps[:-1],
        man.turn_radps[:-1],
        np.diff(man.t_s),
    )
    px = g2i.apply(poses[:, :2]) + np.random.default_rng(seed).normal(0, 0.5, (len(man.t_s), 2))
    return [
        [repr(float(t)), repr(float(u)), repr(float(v)), repr(float(s)), repr(float(w))]
        for t, (u, v), s, w in zip(man.t_s, px, man.speed_mps, man.turn_radps, strict=True)
    ]


def _csv_bytes(header: list[str], rows: list[list[str]]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue().encode("utf-8")


def _mutate(rng: random.Random, header: list[str], rows: list[list[str]]) -> bytes:
    rows = [list(r) for r in rows]
    kind = rng.choice(["cell", "cell", "bytes", "utf16", "drop", "scale", "truncate", "flip"])
    if kind == "cell":
        r, c = rng.randrange(len(rows)), rng.randrange(len(header))
        rows[r][c] = rng.choice(HOSTILE_CELLS)
    elif kind == "drop" and "t_s" in header:
        for r in rows:
            if rng.random() < 0.9:
                r[1] = r[2] = ""
    elif kind == "scale" and "t_s" in header:
        f = rng.choice([1e6, 1e3, 3.0, 1e-3, -1.0])
        for r in rows:
            r[0] = repr(float(r[0]) * f)
    elif kind == "truncate":
        rows = rows[: rng.randrange(0, 6)]
    data = _csv_bytes(header, rows)
    if kind == "bytes":
        b = bytearray(data)
        for _ in range(rng.randrange(1, 20)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        data = bytes(b)
    elif kind == "utf16":
        data = data.decode("utf-8").encode("utf-16")
    elif kind == "flip" and len(rows) > 2:
        data = data.replace(b"\n", b"\r", rng.randrange(1, 5))
    return data


def _calibrate_input(rng: random.Random, folder: Path, motion_rows: list[list[str]]) -> list[str]:
    out = str(folder / "cal.json")
    flags: list[str] = []
    if rng.random() < 0.3:
        flag = rng.choice(["--window-s", "--scale-px", "--image-size"])
        value = rng.choice(
            [
                "1e308",
                "-1",
                "0",
                "nan",
                "inf",
                "1e-300",
                "abc",
                "1e6",
                "100000x100000",
                "0x0",
                "99999999999999999999x1",
                "1280x720",
            ]
        )
        if flag == "--window-s" and rng.random() < 0.3:
            value = "1e308"
        flags = [flag, value]
    if rng.random() < 0.1:
        out = str(folder)  # an output path that is a directory
    if rng.random() < 0.55:
        path = folder / "track.csv"
        header = ["t_s", "u_px", "v_px", "speed_mps", "turn_radps"]
        path.write_bytes(_mutate(rng, header, motion_rows))
        return ["calibrate", "motion", str(path), "--out", out, "--quiet", *flags]
    cam_rows = []
    for _ in range(rng.choice([4, 8, 30])):
        u, v = rng.uniform(50, 1230), rng.uniform(50, 670)
        cam_rows.append([repr(u), repr(v), repr(u / 300.0), repr(v / 310.0 + 0.001 * u)])
    path = folder / "points.csv"
    path.write_bytes(_mutate(rng, ["u_px", "v_px", "x_m", "y_m"], cam_rows))
    flags = [f for f in flags if f != "--window-s"]
    if flags and flags[0] not in ("--scale-px", "--image-size"):
        flags = []
    return ["calibrate", "points", str(path), "--out", out, "--quiet", *flags[:2]]


def _check_trace(folder: Path, counts: Counter[str]) -> None:
    """Every command of a finished run: finite, speed in [0, max_speed], |turn| <= max_turn (the
    scenario's own limits; a multi-robot scenario is checked against the loosest)."""
    trace = folder / "out" / "trace.csv"
    if not trace.exists():
        return
    doc = tomllib.loads((folder / "s.toml").read_text(encoding="utf-8"))
    tables = [doc.get("robot", {}), *doc.get("robots", [])]
    vmax = max(float(t.get("max_speed_mps", 0.5)) for t in tables)
    wmax = max(float(t.get("max_turn_radps", 2.0)) for t in tables)
    with trace.open(encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            counts["commands checked"] += 1
            speed, turn = float(row["speed_mps"] or "nan"), float(row["turn_radps"] or "nan")
            if not (math.isfinite(speed) and math.isfinite(turn)):
                counts["non-finite commands"] += 1
            elif not (0.0 <= speed <= vmax * (1 + 1e-12) and abs(turn) <= wmax * (1 + 1e-12)):
                counts["over-limit commands"] += 1


#: An input that takes longer than this counts as a hang [s] (every run here is a few seconds).
HANG_S = 60.0


def _partial_outputs(folder: Path, code: int) -> list[str]:
    """Leftovers that break "whole outputs or none": temporary files, or an output folder of a
    failed run (a run that failed must leave no output folder of its own)."""
    bad = [p.name for p in folder.rglob("*") if ".partial" in p.name or ".old-" in p.name]
    if code != 0:
        bad += [p.name for p in folder.iterdir() if p.is_dir() and (p / ".pixelpath-run").exists()]
    return bad


def run(n_inputs: int, seed: int) -> dict[str, Any]:
    rng = random.Random(seed)
    motion_rows = _track_rows(seed)
    counts: Counter[str] = Counter()
    examples: dict[str, str] = {}
    for i in range(n_inputs):
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            argv = (
                _scenario_input(rng, folder)
                if rng.random() < 0.4
                else _calibrate_input(rng, folder, motion_rows)
            )
            err = io.StringIO()
            started = time.perf_counter()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                try:
                    code = cli_main(argv)
                except SystemExit as exc:
                    code = int(exc.code or 0)
            if time.perf_counter() - started > HANG_S:
                counts["hangs"] += 1
                examples.setdefault(f"hang {i}", " ".join(a[:80] for a in argv))
            partial = _partial_outputs(folder, code)
            if partial:
                counts["partial outputs"] += 1
                examples.setdefault(f"partial {i}", ", ".join(partial))
            text = err.getvalue()
            counts["inputs"] += 1
            counts[f"{argv[0]} {argv[1] if argv[0] == 'calibrate' else ''}".strip()] += 1
            counts[f"exit {code}"] += 1
            if "Traceback" in text or code == 1:
                counts["tracebacks"] += 1
                examples.setdefault(
                    f"traceback {i}", " ".join(a[:80] for a in argv) + " :: " + text[-400:]
                )
            lines = [ln for ln in text.splitlines() if ln.strip()]
            if code == 2 and (len(lines) != 1 or len(lines[0]) > 300):
                counts["bad error lines"] += 1
                examples.setdefault(f"bad line {i}", text[:300])
            if "Warning" in text:
                counts["warnings on stderr"] += 1
                examples.setdefault(f"warning {i}", text[:300])
            if argv[0] == "sim" and code == 0:
                _check_trace(folder, counts)
    return {"counts": dict(counts), "examples": examples}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    started = time.perf_counter()
    result = run(args.inputs, args.seed)
    elapsed = time.perf_counter() - started
    print(f"fuzz: {args.inputs} inputs, seed {args.seed}, {elapsed:.0f} s")
    for key in (
        "tracebacks",
        "hangs",
        "partial outputs",
        "bad error lines",
        "warnings on stderr",
        "non-finite commands",
        "over-limit commands",
    ):
        result["counts"].setdefault(key, 0)
    for key, value in sorted(result["counts"].items()):
        print(f"  {key:<24} {value}")
    for key, value in list(result["examples"].items())[:20]:
        print(f"--- {key}: {value}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)


if __name__ == "__main__":
    main()
