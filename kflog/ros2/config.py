"""The import config file (``kflog import ros2 --config FILE``): what flags do not say.

JSON (``.json``) or YAML (``.yaml``/``.yml``, read with ruamel's safe loader, so it
cannot run code), validated by :class:`ImportConfig`; unknown keys are errors. Every
key is optional. Example::

    crop_min: [-0.15, -0.2, -0.02]       # segmentation crop box in the object frame (m)
    crop_max: [0.3, 0.2, 0.35]
    object_pose:                         # the object frame, when no tf gives it
      frame: fr3_link0
      position: [0.55, 0.0, 0.0]
      orientation: [0, 0, 0, 1]
    segmentation: {cluster_eps: 0.03}
    self_filter:                         # boxes around the arm removed from every cloud
      - {frame: fr3_hand, lower: [-0.04, -0.11, -0.03], upper: [0.04, 0.11, 0.07]}
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import pydantic
from pydantic import BaseModel, ConfigDict, Field

from kflog import _json as strict_json
from kflog.errors import InputError, describe_validation_error
from schemas import Pose
from schemas.session import Vec3

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class ObjectPose(Pose):
    """A fixed pose of the object frame in ``frame`` (default: the base frame).

    ``position`` (m) and ``orientation`` (unit quaternion x, y, z, w), as a Pose.
    """

    frame: str | None = None


class Segmentation(_Model):
    """Parameters of the open3d segmentation (``kflog.sim.segmentation``; lengths in m)."""

    voxel_size: Positive = 0.01
    plane_threshold: Positive = 0.003
    ransac_iterations: Annotated[int, Field(ge=1)] = 100
    support_band: Positive = 0.05
    cluster_eps: Positive = 0.03
    cluster_min_points: Annotated[int, Field(ge=1)] = 5
    seed: Annotated[int, Field(ge=0)] = 0


class FilterBox(_Model):
    """A box in a tf frame (e.g. the hand) whose points are removed before clustering."""

    frame: str
    lower: Vec3
    upper: Vec3


class ImportConfig(_Model):
    """Everything ``kflog import ros2`` takes from a config file.

    Attributes
    ----------
    crop_min, crop_max : list of 3 float, optional
        The segmentation crop box in the object frame (m); default the task's
        (``kflog.sim.tasks``). Required for a task kflog does not know.
    object_name : str, optional
        Default the task's object, else the object frame's name.
    object_pose : ObjectPose, optional
        The object frame's fixed pose, when tf does not give it.
    segmentation : Segmentation
    self_filter : list of FilterBox
        Boxes (in tf frames, looked up at each cloud's stamp) cut out of every cloud, as
        the simulation cuts out the arm's links.
    keyframe_pose : {"auto", "ee", "message"}
        A keyframe's pose: the end effector's at the keyframe instant (``ee``), or the
        keyframe message's own pose when it is a ``geometry_msgs/msg/PoseStamped``
        (``message``). ``auto`` (default): ``message`` for a PoseStamped keyframe topic,
        else ``ee``.
    max_cloud_gap_s : float
        How far (s) the nearest cloud may be from a keyframe (default 0.5).
    tf_tolerance_s : float
        How far (s) beyond its first/last stamp a dynamic transform is held (default 0.2).
    object_cloud_hz : float
        Rate of the segmented object-cloud stream written to the log (default 2; 0 = only
        the keyframe clouds). Learning reads only the keyframe clouds.
    teacher, robot : str
        Written to the SessionInfo.
    """

    crop_min: Vec3 | None = None
    crop_max: Vec3 | None = None
    object_name: str | None = None
    object_pose: ObjectPose | None = None
    segmentation: Segmentation = Segmentation()
    self_filter: list[FilterBox] = []
    keyframe_pose: Literal["auto", "ee", "message"] = "auto"
    max_cloud_gap_s: Positive = 0.5
    tf_tolerance_s: NonNeg = 0.2
    object_cloud_hz: NonNeg = 2.0
    teacher: str = "human"
    robot: str = "ros2"


def load_config(path: str | Path | None) -> ImportConfig:
    """Read and validate an import config; None gives the defaults.

    Raises
    ------
    InputError
        On a missing or unparsable file, or an invalid value (naming the file, the field
        and the value).
    """
    if path is None:
        return ImportConfig()
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"{path}: cannot read the import config: {exc}") from None
    try:
        if path.suffix in (".yaml", ".yml"):
            from ruamel.yaml import YAML, YAMLError

            try:
                data = YAML(typ="safe").load(text)
            except YAMLError as exc:
                raise ValueError(str(exc).replace("\n", " ")) from None
        elif path.suffix == ".json":
            data = strict_json.loads(text, str(path))  # InputError names the file itself
        else:
            raise ValueError(f"unknown config format {path.suffix!r} (use .json, .yaml or .yml)")
    except ValueError as exc:
        raise InputError(f"{path}: not a valid config file: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InputError(f"{path}: the config must be a mapping of keys (got a "
                         f"{type(data).__name__})")
    try:
        return ImportConfig.model_validate(data)
    except pydantic.ValidationError as exc:
        raise InputError(describe_validation_error(exc, str(path))) from None


__all__ = ["FilterBox", "ImportConfig", "ObjectPose", "Segmentation", "load_config"]
