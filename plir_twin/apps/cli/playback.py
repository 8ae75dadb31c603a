"""``plir render`` (off-screen video of a record) and ``plir view`` (MuJoCo's interactive viewer)."""

from __future__ import annotations

import argparse

from plir_twin.apps.cli.common import bar, load_record, params_of
from plir_twin.apps.cli.options import finite, work_parser
from plir_twin.exceptions import UsageError


def cmd_render(args) -> int:
    from plir_twin.viz.render import select_backend

    select_backend()
    from plir_twin.scenario import load as load_scenario
    from plir_twin.viz.render import render_video

    record = load_record(args.record)
    scenario = load_scenario(args.scenario) if args.scenario else None
    obstacles = scenario.obstacles if scenario else record.scene_obstacles()  # what the record holds, without --scenario
    jumper = scenario.jumper if scenario else record.scene_jumper()
    title = record.name
    if scenario is None and record.scene is None:  # a caption naming an obstacle the video cannot draw would mislead
        title = f"{record.name} (obstacles not drawn: the record holds none; give --scenario FILE)" if record.name else ""
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise UsageError(f"--size must be WIDTHxHEIGHT, got {args.size!r}") from None
    if width <= 0 or height <= 0 or args.fps <= 0:
        raise UsageError(f"--size and --fps must be positive, got {args.size!r} at {args.fps} fps")
    path = render_video(record, args.out, params_of(args), obstacles, args.camera, fps=args.fps, width=width, height=height,
                        title=title, note=f"{'simulated: the twin' if record.model != 'actual' else 'actual'} ({record.model} model)",
                        progress=bar(), jumper=jumper)
    print(f"wrote {path}")
    return 0


def cmd_view(args) -> int:
    from plir_twin.apps.view import run

    if args.speed <= 0:
        raise UsageError(f"--speed must be > 0, got {args.speed:g}")
    frames = run(args.source, params_of(args), args.camera, loop=not args.once, speed=args.speed, scenario=args.scenario)
    print(f"plir view: {frames} frames shown")
    return 0


def add_render_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir render`` subcommand."""
    ren = sub.add_parser("render", help="off-screen video of a saved record (record.npz)", parents=[common, work_parser("render_frames")])
    ren.add_argument("record", help="record.npz from plir solve/simulate/optimise --out")
    ren.add_argument("--scenario", help="scenario file whose obstacles (and [scene.jumper]) are drawn")
    ren.add_argument("--camera", choices=("side", "oblique", "follow", "top"), default="side",
                     help="camera: side (along the line), oblique, follow (tracks the moving gripper), or top (above the line, looking down); default side")
    ren.add_argument("--fps", type=int, default=30, help="frames per second of the video (default 30)")
    ren.add_argument("--size", default="640x480", help="WIDTHxHEIGHT (default 640x480)")
    ren.add_argument("--out", default="renders/video.mp4", help="output MP4 (default renders/video.mp4)")
    ren.set_defaults(func=cmd_render)


def add_view_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir view`` subcommand."""
    view = sub.add_parser("view", help="replay a record (or a simulated scenario) in real time in MuJoCo's viewer (needs a display)",
                          parents=[common])
    view.add_argument("source", metavar="RECORD.npz|SCENARIO", help="record.npz from plir solve/simulate/optimise --out, or a scenario file "
                      "(solved and simulated on the closed-loop twin first)")
    view.add_argument("--scenario", help="scenario file whose obstacles are drawn (with a record)")
    view.add_argument("--camera", choices=("side", "oblique", "follow", "top"), default="side",
                      help="the scene's fixed camera the viewer starts on (default side: the line horizontal; Esc frees it)")
    view.add_argument("--speed", type=finite, default=1.0, help="playback speed, 1 = real time (default 1)")
    view.add_argument("--once", action="store_true", help="play once and close (default: loop until the window is closed)")
    view.set_defaults(func=cmd_view)
