"""Each Foxglove layout in foxglove/ shows data on its kind of log, panel by panel.

``kflog_demo_layout.json`` is for demonstration logs (``kflog record``) and
``kflog_repair_layout.json`` for repair logs (``kflog improve --out``). Every topic, field,
frame and URDF link a panel of a layout references is looked up in a real log of that kind,
written small by the pipeline (conftest.py's ``small_repairs``: three expert demonstrations
of close-box-1 at 40 x 30 and a repair by each method, one episode of two rollouts) and
decoded with plain ``mcap`` + ``mcap_protobuf``, not kflog's reader.
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

FOXGLOVE = Path(__file__).resolve().parents[1] / "foxglove"

#: layout file -> the kind of log it is for
LAYOUTS = {"kflog_demo_layout.json": "demonstration", "kflog_repair_layout.json": "repair"}


class Log:
    """The decoded messages of one log: protobuf messages by topic, and the /tf frames."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.by_topic: dict[str, list] = defaultdict(list)
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, _, pb in reader.iter_decoded_messages():
                self.by_topic[channel.topic].append(pb)
        tf = self.by_topic.get("/tf", [])
        self.frames = {pb.child_frame_id for pb in tf} | {pb.parent_frame_id for pb in tf}

    def messages(self, topic: str) -> list:
        """The messages on ``topic``; fails naming the log when there are none."""
        found = self.by_topic.get(topic, [])
        assert found, f"no message on {topic}"
        return found


@pytest.fixture(scope="module")
def logs(small_repairs) -> dict[str, list[Log]]:
    """Log kind -> real logs of that kind."""
    return {
        "demonstration": [Log(small_repairs["demos"][0])],
        "repair": [Log(small_repairs["bo-pi2"]), Log(small_repairs["pi2-es-cov"])],
    }


def resolve(pb, path: str) -> object:
    """Follow a Foxglove message path (``a.b[0]``) into ``pb``; fails when a field is not in
    the message's schema. An index past the end of a repeated field gives None (a belief
    over 4 goal states in the layout, a skill with 3 in the log: that series is empty)."""
    value = pb
    for part in [p for p in path.split(".") if p]:
        m = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", part)
        assert m, f"unreadable path part {part!r}"
        name, index = m.group(1), m.group(2)
        assert name in value.DESCRIPTOR.fields_by_name, (
            f"{value.DESCRIPTOR.full_name} has no field {name!r}")
        value = getattr(value, name)
        if index is not None:
            if int(index) >= len(value):
                return None
            value = value[int(index)]
    return value


def plotted(log: Log, path: str) -> list[float]:
    """The numbers a plot path (``/topic{field==value}.a.b[i]``) reads from ``log``."""
    m = re.fullmatch(r"(/[\w/]+)(?:\{(\w+)==(\w+)\})?\.(.+)", path)
    assert m, f"unreadable plot path {path!r}"
    topic, field, want, rest = m.groups()
    rows = log.messages(topic)
    if field:
        assert field in rows[0].DESCRIPTOR.fields_by_name, f"{path}: no field {field}"
        rows = [pb for pb in rows if str(getattr(pb, field)).lower() == want.lower()]
        assert rows, f"{path}: no message passes the filter"
    values = [resolve(pb, rest) for pb in rows]
    return [float(v) for v in values
            if isinstance(v, float | int) and not isinstance(v, bool)]


def check_plot(log: Log, config: dict, tmp_path: Path) -> None:
    paths = [p["value"] for p in config["paths"]]
    assert paths, "a plot without series"
    series = {p: plotted(log, p) for p in paths}
    for p, values in series.items():
        # only an index past the end may be empty (goal_belief[3] of a 3-goal-state skill)
        assert values or re.search(r"\[\d+\]$", p), f"{p}: no number"
    assert any(series.values()), "no series of the plot has data"
    if config.get("xAxisVal") == "custom":
        assert plotted(log, config["xAxisPath"]["value"])


def check_3d(log: Log, config: dict, tmp_path: Path) -> None:
    from kflog.urdf import RobotModel, write_panda_urdf

    assert config["followTf"] in log.frames, f"follows {config['followTf']}, not in /tf"
    for topic, settings in config["topics"].items():
        log.messages(topic)
        if "cameraInfoTopic" in settings:
            log.messages(settings["cameraInfoTopic"])
    for layer in config.get("layers", {}).values():
        if layer["layerId"] == "foxglove.Grid":
            assert layer["frameId"] in log.frames
        elif layer["layerId"] == "foxglove.Urdf":
            # the robot of the file python -m kflog.urdf writes; Foxglove places each of its
            # links by /tf, so every link needs a frame there
            assert layer["sourceType"] == "filePath" and layer["framePrefix"] == ""
            urdf = write_panda_urdf(tmp_path / Path(layer["filePath"]).name)
            text = urdf.read_text()
            assert "package://" not in text and "file:///" in text
            for url in {u.split('"')[0] for u in text.split('filename="file://')[1:]}:
                assert Path(url).is_file(), url
            links = set(RobotModel.from_urdf(urdf).links)
            assert links <= log.frames, f"links without a /tf frame: {links - log.frames}"
        else:
            raise AssertionError(f"no check for a 3D layer {layer['layerId']}")


def check_image(log: Log, config: dict, tmp_path: Path) -> None:
    mode = config["imageMode"]
    log.messages(mode["imageTopic"])
    assert len(log.messages(mode["calibrationTopic"])) == 1


def check_raw(log: Log, config: dict, tmp_path: Path) -> None:
    log.messages(config["topicPath"])


#: panel type (the part of its id before "!") -> the check of one such panel on one log
CHECKS = {"3D": check_3d, "Plot": check_plot, "Image": check_image, "RawMessages": check_raw}


def leaves(node: dict | str) -> list[str]:
    """The panel ids of a layout tree."""
    if isinstance(node, str):
        return [node]
    return leaves(node["first"]) + leaves(node["second"])


def test_every_layout_is_for_a_kind_of_log():
    assert sorted(p.name for p in FOXGLOVE.glob("*.json")) == sorted(LAYOUTS)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_every_panel_of_the_layout_has_data_on_its_kind_of_log(name, logs, tmp_path):
    layout = json.loads((FOXGLOVE / name).read_text())
    panels = layout["configById"]
    # every panel of the tree is configured and every configured panel is placed
    assert sorted(leaves(layout["layout"])) == sorted(panels)
    for log in logs[LAYOUTS[name]]:
        for panel, config in panels.items():
            kind = panel.split("!")[0]
            assert kind in CHECKS, f"{name}: no check for a {kind} panel ({panel})"
            try:
                CHECKS[kind](log, config, tmp_path)
            except AssertionError as exc:
                raise AssertionError(f"{name}, panel {panel}, on {log.path.name}: {exc}") from exc


def test_the_demonstration_layout_has_the_camera_and_the_repair_layout_the_returns():
    demo = json.loads((FOXGLOVE / "kflog_demo_layout.json").read_text())["configById"]
    repair = json.loads((FOXGLOVE / "kflog_repair_layout.json").read_text())["configById"]
    assert {c["imageMode"]["imageTopic"] for k, c in demo.items() if k.startswith("Image!")} == {
        "/camera/rgb", "/camera/depth"}
    plotted_topics = {p["value"].split(".")[0].split("{")[0]
                      for k, c in repair.items() if k.startswith("Plot!") for p in c["paths"]}
    assert {"/policy/episode", "/policy/rollout", "/reward/step"} <= plotted_topics
    # both draw the arm
    for panels in (demo, repair):
        (three_d,) = [c for k, c in panels.items() if k.startswith("3D!")]
        assert any(v["layerId"] == "foxglove.Urdf" for v in three_d["layers"].values())
