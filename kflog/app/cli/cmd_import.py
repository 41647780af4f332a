"""``kflog import ros2``: rosbag2 recordings of keyframe demonstrations -> kflog logs."""

from __future__ import annotations

import argparse
from pathlib import Path

from kflog.app.cli import _types as ty
from kflog.app.cli._grammar import add_json

EXAMPLE = """\
examples (a bag exported from the simulation, so it runs without ROS):
  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/
  kflog export ros2 demos/close-box-1_expert_s0_d00.mcap --out bags/demo0
  kflog export ros2 demos/close-box-1_expert_s0_d01.mcap --out bags/demo1
  kflog import ros2 bags/demo0 bags/demo1 --out imported/ --task close-box-1 \\
      --cloud-topic /camera/camera/depth/color/points --keyframe-topic /keyframe \\
      --ee-frame fr3_hand_tcp --object-frame tag36h11:0
  kflog learn imported/*.mcap --out imported.json

Each BAG is one demonstration: a rosbag2 folder (metadata.yaml + .mcap or .db3 files),
or a single .mcap or .db3 file. One log per bag is written to --out, named after the bag.
A bag that fails is reported and the others are still imported (exit code 1).
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``import`` subcommand and its ``ros2`` source."""
    p = subparsers.add_parser(
        "import", help="import demonstrations recorded elsewhere (rosbag2) as kflog logs",
        description="Import demonstrations recorded by other tools as kflog demonstration "
        "logs, which `kflog learn` reads.")
    sources = p.add_subparsers(dest="source", metavar="SOURCE", required=True)
    r = sources.add_parser(
        "ros2", help="rosbag2 bags (MCAP or sqlite3), one demonstration per bag",
        description="Import rosbag2 bags (MCAP or sqlite3; no ROS install needed), one\n"
        "demonstration per bag: the end effector's pose in the object frame from /tf and\n"
        "/tf_static (chains of any length, interpolated) or a PoseStamped topic, keyframes\n"
        "from a topic, and PointCloud2 clouds segmented like the simulation's (crop box,\n"
        "table plane, clustering).",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("bags", nargs="+", type=Path, metavar="BAG",
                   help="rosbag2 folder, .mcap or .db3 file")
    r.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    r.add_argument("--overwrite", action="store_true",
                   help="replace logs that exist in --out (default: refuse, naming them)")
    add_json(r, "one entry per bag (its log, or its error)")
    r.add_argument("--task", required=True, metavar="NAME",
                   help="task name; a kflog task (e.g. close-box-1) also gives the crop box")
    r.add_argument("--cloud-topic", required=True, metavar="TOPIC",
                   help="sensor_msgs/msg/PointCloud2 topic of the depth camera")
    r.add_argument("--keyframe-topic", required=True, metavar="TOPIC",
                   help="any message marks a keyframe (header stamp, else receive time); "
                   "sensor_msgs/msg/Joy needs --keyframe-button")
    r.add_argument("--ee-frame", metavar="FRAME",
                   help="the end effector's tf frame, e.g. fr3_hand_tcp (required without "
                   "--ee-topic)")
    r.add_argument("--object-frame", required=True, metavar="FRAME",
                   help="the object's tf frame, e.g. tag36h11:0 (or a fixed pose in --config)")
    r.add_argument("--base-frame", metavar="FRAME",
                   help="the frame written as kflog's world (default: the root of the "
                   "object's tf tree)")
    r.add_argument("--ee-topic", metavar="TOPIC",
                   help="geometry_msgs/msg/PoseStamped topic of the end effector, instead of tf")
    r.add_argument("--joint-states-topic", metavar="TOPIC",
                   help="sensor_msgs/msg/JointState topic of the arm (e.g. /joint_states), "
                   "written as /robot/joint_states at most ~10 Hz (default: none)")
    r.add_argument("--keyframe-button", type=ty.int_in(0, 1023), metavar="N",
                   help="the Joy button (0-based) whose press (0 -> 1) marks a keyframe")
    r.add_argument("--config", type=Path, metavar="FILE",
                   help="JSON or YAML: crop box, fixed object pose, segmentation, "
                   "self-filter boxes (see kflog/ros2/config.py)")
    r.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Import every bag; print one line per bag; exit 1 if any failed."""
    import sys
    import warnings

    from kflog.errors import DataWarning, printable
    from kflog.ros2 import ImportOptions, import_bags, load_config

    opts = ImportOptions(
        task=args.task, cloud_topic=args.cloud_topic, keyframe_topic=args.keyframe_topic,
        object_frame=args.object_frame, ee_frame=args.ee_frame, ee_topic=args.ee_topic,
        base_frame=args.base_frame, keyframe_button=args.keyframe_button,
        joint_states_topic=args.joint_states_topic, config=load_config(args.config),
        config_path=str(args.config or ""))

    def report(bag: Path, r: object) -> None:
        if args.json:
            return
        if isinstance(r, Exception):
            print(f"kflog import: error: {printable(str(r))}", file=sys.stderr)
        else:
            for w in r.warnings:
                print(f"kflog import: warning: {w}", file=sys.stderr)
            print(f"{bag} -> {r.log}  {len(r.poses)} keyframes  {r.n_ee_samples} poses  "
                  f"object points per keyframe {r.cloud_points}")

    with warnings.catch_warnings():  # printed by report(), once, without a source line
        warnings.simplefilter("ignore", DataWarning)
        results = import_bags(args.bags, args.out, opts, on_result=report,
                              overwrite=args.overwrite)
    failed = sum(isinstance(r, Exception) for r in results)
    if args.json:
        import json

        print(json.dumps({"out": str(args.out), "imported": len(results) - failed,
                          "bags": [{"bag": str(b), "error": printable(str(r))}
                                   if isinstance(r, Exception) else
                                   {"bag": str(b), "log": str(r.log), "keyframes": len(r.poses)}
                                   for b, r in zip(args.bags, results, strict=True)]}))
        return 1 if failed else 0
    print(f"{len(results) - failed}/{len(results)} bags imported into {args.out}")
    return 1 if failed else 0
