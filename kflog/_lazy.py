"""Lazy public names of a package (PEP 562): imported from their module on first use.

So that importing a light part of kflog (``kflog --help`` builds its parser from a few
constants) does not load numpy, scikit-learn, pybullet, open3d or rosbags.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_getattr(package: str, where: Mapping[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``package``: name -> the module that defines it.

    Parameters
    ----------
    package : str
        The package's ``__name__`` (for the error message).
    where : mapping of str to str
        Public name -> dotted module path.
    """

    def __getattr__(name: str) -> Any:
        if name in where:
            return getattr(importlib.import_module(where[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
