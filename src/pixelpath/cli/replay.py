"""``pixelpath replay REC.mcap`` and ``pixelpath export REC.mcap --out DIR``.

``replay`` rebuilds the loop from the configuration the recording carries (same code, same config,
same calibration) and re-runs it on the recorded measurements through
:func:`pixelpath.runtime.run` (:func:`pixelpath.record.replay.replay`), then compares every command
with the recorded one, float64 byte for byte. Exit codes: 0 identical, 3 a command differs, 2 bad
input (not a recording, a config that no longer validates).
"""

from __future__ import annotations

import argparse
import json
import tomllib
from typing import Any

from pixelpath.cli._console import EXIT_OK
from pixelpath.errors import ConfigError

__all__ = ["EXIT_REPLAY_DIFFERS", "add_replay_parser", "loop_of_recording"]

#: ``pixelpath replay``: the replayed commands differ from the recorded ones.
EXIT_REPLAY_DIFFERS = 3


def add_replay_parser(sub: Any) -> None:
    p = sub.add_parser(
        "replay",
        help="re-run the loop on a recording and check the commands",
        description="Re-run the loop on the measurements of a pixelpath run recording and check "
        "that every command comes out bit for bit as recorded (exit 0; 3 if one differs).",
    )
    p.add_argument("recording", metavar="REC.mcap")
    from pixelpath.cli.console import add_console_options

    add_console_options(p, kind="replay")
    p.set_defaults(func=_cmd_replay)


def loop_of_recording(recording: Any) -> Any:
    """The loop that the recorded run used, rebuilt from the config and calibration it carries."""
    from pixelpath.io.calibration_json import calibration_from_dict
    from pixelpath.live.build import live_loop
    from pixelpath.live.config import lab_image_model, parse_live_config

    doc = recording.config
    try:
        config = parse_live_config(tomllib.loads(doc["config_toml"]), "recorded config")
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"recording: the recorded config is not TOML ({exc})") from None
    if config.calibration.source == "file":
        text = doc.get("calibration_json")
        if text is None:
            raise ConfigError("recording: the calibration is missing from /pixelpath/config")
        model = calibration_from_dict(json.loads(text), source="recorded calibration").model
    else:
        model = lab_image_model(config)
    size = doc.get("image_size_px")
    if size is None:
        raise ConfigError("recording: image_size_px is missing from /pixelpath/config")
    return live_loop(config, model, (int(size[0]), int(size[1])))


def _cmd_replay(args: argparse.Namespace) -> int:
    from pixelpath.record.replay import read_recording, replay

    if args.console:
        return _replay_console(args)
    recording = read_recording(args.recording)
    loop = loop_of_recording(recording)
    result = replay(recording, loop)
    k, r = result.recorded.shape[:2]
    if result.identical:
        extra = "" if result.outputs_identical else " (other outputs differ)"
        print(f"replayed {k} steps of {r} robot(s): every command identical (float64 bytes){extra}")
        return EXIT_OK
    print(
        f"replayed {k} steps of {r} robot(s): commands differ from step {result.first_mismatch} on"
    )
    return EXIT_REPLAY_DIFFERS


def _replay_console(args: argparse.Namespace) -> int:
    """``replay REC.mcap --console``: the recording in the console until Ctrl-C (read-only)."""
    from pixelpath.console.replay import ReplayConsole, load_view

    view = load_view(args.recording)
    console = ReplayConsole(
        view, host=args.host, port=args.port, token=args.token, speed=args.speed
    )
    try:
        console.start()
        images = len(view.frames)
        print(
            f"pixelpath console: {console.url}  (Ctrl-C to stop)\n"
            f"  {args.recording}: {len(view.outputs)} steps, {view.times_s[-1] - view.times_s[0]:.2f} s, "
            f"{images} camera image(s), robots {', '.join(str(r) for r in view.robots)}",
            flush=True,
        )
        if console.server.security.token is not None and args.token is None:
            print("  the token was generated for this run; open the address above", flush=True)
        console.run()
    except KeyboardInterrupt as exc:
        if type(exc) is not KeyboardInterrupt:  # SIGTERM (the CLI's Terminated): exit 143
            raise
    finally:
        console.close()
    return EXIT_OK
