"""kflog: typed MCAP logs for keyframe skill learning, with a built-in Panda simulation."""

#: The package version (pyproject.toml reads it from here; a literal, so that importing
#: kflog, e.g. for ``kflog --help``, reads no package metadata).
__version__ = "0.1.0"

__all__ = ["__version__"]
