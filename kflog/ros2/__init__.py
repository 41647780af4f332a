"""rosbag2 recordings in and out of kflog: ``kflog import ros2`` and ``kflog export ros2``.

Bags are read and written with ``rosbags`` (pure Python, the standard ROS 2 message
definitions, no ROS install), MCAP or sqlite3 storage.

- :func:`import_bag` / :func:`import_bags`: one bag per demonstration -> one kflog
  demonstration log each, which ``kflog learn`` reads as it reads ``kflog record``'s;
- :func:`export_log`: a kflog demonstration log -> a bag with ``/tf``, ``/tf_static``,
  PointCloud2, an end-effector PoseStamped and a keyframe topic (:class:`BagLayout`);
- :class:`TfBuffer`: tf chains of any length, interpolated in time;
- :mod:`kflog.ros2.pointcloud2`: PointCloud2 in any common layout <-> arrays.
"""

from kflog._lazy import lazy_getattr

# Imported lazily (PEP 562), as kflog.sim: `kflog --help` does not load rosbags or open3d.
_WHERE = {
    "ImportConfig": "kflog.ros2.config", "load_config": "kflog.ros2.config",
    "BagLayout": "kflog.ros2.exporter", "ExportResult": "kflog.ros2.exporter",
    "export_log": "kflog.ros2.exporter",
    "ImportOptions": "kflog.ros2.importer", "ImportResult": "kflog.ros2.importer",
    "import_bag": "kflog.ros2.importer", "import_bags": "kflog.ros2.importer",
    "log_name": "kflog.ros2.importer",
    "TfBuffer": "kflog.ros2.tf_buffer",
}

__getattr__ = lazy_getattr(__name__, _WHERE)


__all__ = [
    "BagLayout",
    "ExportResult",
    "ImportConfig",
    "ImportOptions",
    "ImportResult",
    "TfBuffer",
    "export_log",
    "import_bag",
    "import_bags",
    "load_config",
    "log_name",
]
