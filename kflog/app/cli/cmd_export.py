"""``kflog export ros2``: a kflog demonstration log -> a rosbag2 bag of a real rig's topics."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from kflog.app.cli import _types as ty
from kflog.app.cli._grammar import add_json, add_overwrite

EXAMPLE = """\
examples:
  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/
  kflog export ros2 demos/close-box-1_expert_s0_d00.mcap --out bags/demo0
  kflog export ros2 demos/close-box-1_expert_s0_d00.mcap --out bags/demo0_db3 \\
      --storage sqlite3 --keyframes joy --joy-button 4 --organised

The bag has /tf, /tf_static (fr3_link0 -> fr3_hand -> fr3_hand_tcp, a camera and an
AprilTag frame tag36h11:0 on the object), PointCloud2 clouds with the table plane, the
end effector as a PoseStamped and a keyframe topic; the command prints the
`kflog import ros2` line that reads it back.
"""


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--camera takes WxH, e.g. 160x120 (got {text!r})") \
            from None
    if w < 8 or h < 8:
        raise argparse.ArgumentTypeError(f"--camera must be at least 8x8 (got {text!r})")
    return w, h


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``export`` subcommand and its ``ros2`` target."""
    from kflog.constants import CLOUD_LAYOUT_NAMES

    p = subparsers.add_parser(
        "export", help="write a kflog demonstration log in another tool's format (rosbag2)",
        description="Write kflog demonstration logs in other tools' formats.")
    targets = p.add_subparsers(dest="target", metavar="TARGET", required=True)
    r = targets.add_parser(
        "ros2", help="a rosbag2 bag (MCAP or sqlite3) with the topics a real rig records",
        description="Write a demonstration log as a rosbag2 bag with /tf, /tf_static,\n"
        "PointCloud2 clouds in a camera optical frame (the table plane included), the end\n"
        "effector as a PoseStamped and a keyframe topic: a way to try `kflog import ros2`,\n"
        "and kflog's simulator as a data source for ROS tools.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("log", type=Path, metavar="LOG", help="a kflog demonstration log (.mcap)")
    r.add_argument("--out", type=Path, required=True, metavar="BAG",
                   help="the bag folder to create")
    add_overwrite(r, "--out bag (a folder holding a rosbag2 bag's metadata.yaml, replaced "
                     "once the new bag is complete)")
    add_json(r, "what was written")
    r.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                   help="rosbag2 storage (default mcap, the default since ROS 2 Iron)")
    r.add_argument("--keyframes", choices=("pose", "header", "joy", "empty", "bool"),
                   default="pose", help="keyframe messages on /keyframe: the keyframe pose as "
                   "geometry_msgs/PoseStamped (default), std_msgs/Header, std_msgs/Empty or "
                   "std_msgs/Bool; or sensor_msgs/Joy button presses on /joy")
    r.add_argument("--joy-button", type=ty.int_in(0, 1023), default=0, metavar="N",
                   help="the Joy button pressed at each keyframe (default 0)")
    r.add_argument("--cloud-layout", choices=sorted(CLOUD_LAYOUT_NAMES), default="xyzrgb",
                   help="PointCloud2 fields (default xyzrgb: x y z rgb, 16 bytes a point)")
    r.add_argument("--organised", action="store_true",
                   help="organised clouds (a depth image, NaN where nothing is hit)")
    r.add_argument("--camera", type=_size, default=(160, 120), metavar="WxH",
                   help="depth image size of organised clouds and of the table (default "
                   "160x120, kflog record's camera)")
    # The defaults are BagLayout's (not imported here: `kflog --help` loads no rosbags).
    names = r.add_argument_group(
        "frame and topic names", "another rig's layout (the printed import command uses them)")
    names.add_argument("--ee-frame", metavar="FRAME",
                       help="the tool centre point's tf frame (default fr3_hand_tcp)")
    names.add_argument("--object-frame", metavar="FRAME",
                       help="the object's tf frame, an AprilTag's (default tag36h11:0)")
    names.add_argument("--base-frame", metavar="FRAME",
                       help="the robot base, kflog's world (default fr3_link0)")
    names.add_argument("--cloud-topic", metavar="TOPIC",
                       help="the PointCloud2 topic (default /camera/camera/depth/color/points)")
    names.add_argument("--keyframe-topic", metavar="TOPIC",
                       help="the keyframe topic (default /keyframe, /joy with --keyframes joy)")
    r.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Export the log and print the import command that reads the bag."""
    from kflog.ros2 import BagLayout, export_log

    names = {k: v for k in ("ee_frame", "object_frame", "base_frame", "cloud_topic")
             if (v := getattr(args, k)) is not None}
    layout = BagLayout(keyframes=args.keyframes, joy_button=args.joy_button,
                       keyframe_topic=args.keyframe_topic or (
                           "/joy" if args.keyframes == "joy" else "/keyframe"),
                       cloud_layout=args.cloud_layout, organised=args.organised,
                       camera_width=args.camera[0], camera_height=args.camera[1], **names)
    r = export_log(args.log, args.out, storage=args.storage, layout=layout,
                   overwrite=args.overwrite)
    line = ["kflog", "import", "ros2", str(r.bag), "--out", "imported/", "--task", r.task,
            *layout.import_args()]
    if args.json:
        import json

        print(json.dumps({"log": str(args.log), "bag": str(r.bag), "storage": args.storage,
                          "storage_file": str(r.storage_file), "counts": dict(r.counts),
                          "import_command": shlex.join(line)}))
        return 0
    print(f"{args.log} -> {r.bag} ({args.storage}, {r.storage_file.name})")
    for topic, n in sorted(r.counts.items()):
        print(f"  {topic:<48} {n:>6}")
    print("read it back with:")
    print("  " + shlex.join(line))
    return 0
