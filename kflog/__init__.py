"""kflog: typed MCAP logs for keyframe skill learning, with a built-in Panda simulation."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("kflog")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
