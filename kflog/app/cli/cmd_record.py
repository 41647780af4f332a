"""``kflog record``: record keyframe demonstrations in the built-in simulation."""

from __future__ import annotations

import argparse

from kflog.app.cli import _types as ty
from kflog.app.cli._live import add_live_argument, live_session
from kflog.constants import IMAGE_HZ, N_DEMOS, RECORD_CAMERA_HEIGHT, RECORD_CAMERA_WIDTH
from kflog.sim.tasks import TASK_NAMES
from kflog.sim.teachers import TEACHERS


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
    p.add_argument("--teacher", default="expert", choices=sorted(TEACHERS))
    p.add_argument("--demos", type=ty.int_in(1, 1000), default=N_DEMOS,
                   help=f"number of demonstrations (default {N_DEMOS})")
    p.add_argument("--seed", type=ty.seed, default=0, help="recording seed (default 0)")
    p.add_argument("--out", default="demos", help="output directory (default demos/)")
    p.add_argument("--width", type=ty.int_in(1, ty.MAX_CAMERA_PX), default=RECORD_CAMERA_WIDTH,
                   help=f"camera width in pixels (default {RECORD_CAMERA_WIDTH})")
    p.add_argument("--height", type=ty.int_in(1, ty.MAX_CAMERA_PX), default=RECORD_CAMERA_HEIGHT,
                   help=f"camera height (default {RECORD_CAMERA_HEIGHT})")
    p.add_argument("--noise", type=ty.float_in(0.0, 0.1), default=0.0,
                   help="depth noise std (m) at 1 m, e.g. 0.0015 for a Kinect v1 (default 0)")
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
    add_live_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Record the demonstrations and print one line per log."""
    from kflog.errors import InputError
    from kflog.progress_bar import progress_bar
    from kflog.record import record_demonstrations
    from kflog.sim.camera import CameraConfig

    if args.seed < 0:
        raise InputError(f"--seed must be >= 0 (got {args.seed})")
    try:
        camera = CameraConfig(width=args.width, height=args.height, noise_std=args.noise)
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    with live_session(args), progress_bar(total=args.demos, desc=f"record {args.task}",
                                          unit="demo") as bar:
        results = record_demonstrations(args.task, args.teacher, args.demos, args.seed, args.out,
                                        camera=camera, gui=args.gui,
                                        on_demo=lambda _r: bar.update(1),
                                        redo_failed=args.redo_failed,
                                        overwrite=args.overwrite,
                                        images_hz=args.image_hz if args.images == "on" else None)
    for r in results:
        status = "success" if r.success else "FAILED"
        print(f"{r.path}  {len(r.labels)} keyframes  {r.n_samples} samples  {status}")
    n_ok = sum(r.success for r in results)
    print(f"{n_ok}/{len(results)} demonstrations succeeded")
    return 0
