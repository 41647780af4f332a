"""``kflog record``: record keyframe demonstrations in the built-in simulation."""

from __future__ import annotations

import argparse
from pathlib import Path

from kflog.app.cli import _types as ty
from kflog.app.cli._camera import add_camera_noise_argument
from kflog.app.cli._grammar import add_json, add_out, add_quiet
from kflog.app.cli._live import add_live_argument, live_file, live_session
from kflog.constants import (
    CAMERA_HEIGHT,
    CAMERA_WIDTH,
    IMAGE_HZ,
    N_DEMOS,
    TASK_NAMES,
    TEACHER_NAMES,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``record`` subcommand."""
    p = subparsers.add_parser(
        "record",
        help="record keyframe demonstrations (one MCAP log each) in the Panda simulation",
        description="Record keyframe demonstrations of a task in the built-in pybullet Panda "
        "simulation, one MCAP log per demonstration. The same --seed gives the same keyframes. "
        "Each log is streamed to disk as it is recorded (NAME.mcap.partial until the "
        "demonstration ends; after a crash, kflog recover NAME.mcap.partial).",
        epilog="examples:\n"
        "  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/\n"
        "  kflog record --task open-drawer --teacher naive --demos 1 --seed 1 --out naive/\n",
    )
    p.add_argument("--task", required=True, choices=TASK_NAMES)
    p.add_argument("--teacher", default="expert", choices=TEACHER_NAMES)
    p.add_argument("--demos", type=ty.int_in(1, 1000), default=N_DEMOS,
                   help=f"number of demonstrations (default {N_DEMOS})")
    p.add_argument("--seed", type=ty.seed, default=0, help="recording seed (default 0)")
    add_out(p, help="output folder (default demos/)", metavar="DIR", default="demos", type=str)
    p.add_argument("--width", type=ty.int_in(1, ty.MAX_CAMERA_PX), default=CAMERA_WIDTH,
                   help=f"camera width in pixels (default {CAMERA_WIDTH}, as in every command)")
    p.add_argument("--height", type=ty.int_in(1, ty.MAX_CAMERA_PX), default=CAMERA_HEIGHT,
                   help=f"camera height in pixels (default {CAMERA_HEIGHT})")
    add_camera_noise_argument(p, "--noise")
    p.add_argument("--redo-failed", type=ty.int_in(0, 100), default=0, metavar="N",
                   help="repeat a demonstration that fails the physical test, up to N times, "
                   "as a teacher who sees the result would; rejected logs go to OUT/rejected/ "
                   "(default 0: keep every demonstration)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the logs of an earlier recording with the same task, teacher "
                   "and seed in OUT (default: refuse, naming them)")
    p.add_argument("--images", choices=("on", "off"), default="on",
                   help="the camera's RGB and depth images on /camera/rgb and /camera/depth, "
                   "at every keyframe and at --image-hz between them (default on; off for "
                   "small logs)")
    p.add_argument("--image-hz", type=ty.float_in(0.1, 10.0), default=IMAGE_HZ, metavar="HZ",
                   help=f"rate of the images between keyframes (default {IMAGE_HZ:g} Hz)")
    p.add_argument("--gui", action="store_true", help="show the pybullet GUI")
    add_json(p, "the recorded logs")
    add_quiet(p)
    add_live_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Record the demonstrations and print one line per log."""
    from kflog._files import check_outputs
    from kflog.errors import InputError
    from kflog.progress_bar import progress_bar
    from kflog.record import demo_filename, record_demonstrations
    from kflog.sim.camera import CameraConfig

    if args.seed < 0:
        raise InputError(f"--seed must be >= 0 (got {args.seed})")
    logs = [Path(args.out) / demo_filename(args.task, args.teacher, args.seed, d)
            for d in range(args.demos)]  # no inputs: declared for the clean-up on a full disk
    check_outputs([], [*((f"log {p.name}", p) for p in logs), ("--live", live_file(args))])
    try:
        camera = CameraConfig(width=args.width, height=args.height, noise_std=args.camera_noise)
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    with live_session(args), progress_bar(enabled=not args.quiet, total=args.demos,
                                          desc=f"record {args.task}", unit="demo") as bar:
        results = record_demonstrations(args.task, args.teacher, args.demos, args.seed, args.out,
                                        camera=camera, gui=args.gui,
                                        on_demo=lambda _r: bar.update(1),
                                        redo_failed=args.redo_failed,
                                        overwrite=args.overwrite,
                                        images_hz=args.image_hz if args.images == "on" else None)
    if args.json:
        import json

        print(json.dumps({"logs": [{"log": str(r.path), "keyframes": len(r.labels),
                                    "samples": r.n_samples, "task_success": r.task_success}
                                   for r in results],
                          "succeeded": sum(r.task_success for r in results)}))
        return 0
    for r in results:
        status = "success" if r.task_success else "FAILED"
        print(f"{r.path}  {len(r.labels)} keyframes  {r.n_samples} samples  {status}")
    n_ok = sum(r.task_success for r in results)
    print(f"{n_ok}/{len(results)} demonstrations succeeded")
    return 0
