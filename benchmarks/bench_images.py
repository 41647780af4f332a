"""What a demonstration log's camera images and joint states cost.

For each camera resolution: the CPU time (process time, all threads) of one image pair
(PNG of the colour image, ``16UC1`` depth, both encoded for the log) against one 10 Hz
sample's capture and segmentation, and the size of one close-box-1 demonstration
written in one go with and without images (``docs/log_format.md``, "Sizes").

    python benchmarks/bench_images.py            # 160 x 120 and 640 x 480
    python benchmarks/bench_images.py --quick    # 160 x 120 only
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from kflog.constants import Topic
from kflog.log import LogReader, LogWriter
from kflog.log._codecs import encoder_for
from kflog.record import record_demonstrations
from kflog.record.images import depth_message, encode_png
from kflog.sim import CameraConfig, PandaTaskEnv
from schemas import CompressedImage, RawImage

_IMAGES = (Topic.CAMERA_RGB, Topic.CAMERA_DEPTH, Topic.CAMERA_CALIBRATION)
_ROBOT = (Topic.JOINT_STATES, Topic.KEYFRAME_MARKERS, "links")


def _cpu_ms(fn, n: int) -> float:
    t = time.process_time()
    for _ in range(n):
        fn()
    return 1e3 * (time.process_time() - t) / n


def _size_in_one_go(path: Path, drop: tuple[str, ...]) -> int:
    """Bytes of the log's messages but ``drop`` (topics; ``"links"``: the arm's links on
    ``/tf``), written by one unthreaded writer."""
    from kflog.urdf import RobotModel, panda_urdf

    links = set(RobotModel.from_urdf(panda_urdf()).links) - {"panda_hand"}
    r = LogReader(path)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "x.mcap"
        with LogWriter(out, session=r.session, threaded=False, flush_interval_s=3600) as w:
            for m in r.messages():
                link = m.topic == Topic.TF and m.message.child_frame_id in links
                if m.topic != Topic.SESSION and m.topic not in drop and not (
                        link and "links" in drop):
                    w.write(m.topic, m.message, m.log_time_ns)
        return out.stat().st_size


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="160 x 120 only")
    args = p.parse_args()
    sizes = [(160, 120)] if args.quick else [(160, 120), (640, 480)]
    rgb_enc, depth_enc = encoder_for(CompressedImage), encoder_for(RawImage)
    for w, h in sizes:
        with PandaTaskEnv("close-box-1", camera=CameraConfig(width=w, height=h)) as env:
            env.reset(seed=0)
            sample = _cpu_ms(env.object_cloud, 5)
            rgb, depth = env.camera.last_images()
            png = encode_png(rgb)

            def one_pair(rgb=rgb, depth=depth) -> None:
                rgb_enc.encode(CompressedImage(data=encode_png(rgb)), 0)
                depth_enc.encode(depth_message(depth), 0)

            pair = _cpu_ms(one_pair, 20)
        with tempfile.TemporaryDirectory() as d:
            (r,) = record_demonstrations("close-box-1", "expert", 1, 0, d,
                                         camera=CameraConfig(width=w, height=h))
            full = _size_in_one_go(r.path, ())
            no_images = _size_in_one_go(r.path, _IMAGES)
            neither = _size_in_one_go(r.path, _IMAGES + _ROBOT)
            pairs = LogReader(r.path).topics[Topic.CAMERA_RGB].count
        print(f"{w}x{h}: image pair {pair:.1f} ms CPU (PNG {len(png) / 1e3:.1f} kB, depth "
              f"{2 * w * h / 1e3:.0f} kB raw) vs capture + segmentation {sample:.1f} ms a "
              f"sample; demonstration ({r.n_samples} samples, {pairs} image pairs) in one "
              f"go: {neither / 1e3:.0f} kB without joint states, links and markers, "
              f"{no_images / 1e3:.0f} kB with them, {full / 1e3:.0f} kB with images "
              f"(+{(full - no_images) / pairs / 1e3:.1f} kB a pair)")


if __name__ == "__main__":
    main()
