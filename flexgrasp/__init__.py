"""flexgrasp: full-body humans grasping objects in scenes (FLEX, CVPR 2023).

Data flows one way: scene -> problem -> search -> result -> evaluation / viewer / export
(``docs/architecture.md``).

    import flexgrasp
    result = flexgrasp.grasp(flexgrasp.load_scene("scene.yaml"), flexgrasp.Config())
    result.save("out/")

The search's names are loaded on first use (PEP 562): ``import flexgrasp`` and the command
line's help stay fast, without torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

# first: the OpenMP spin count must be set before torch loads (flexgrasp/openmp.py)
import flexgrasp.openmp  # noqa: F401, I001
from flexgrasp.config import Config
from flexgrasp.errors import ConfigError, FlexgraspError, MeshError, ModelFileError
from flexgrasp.version import __version__

if TYPE_CHECKING:  # what the lazy names are, for type checkers and editors
    from flexgrasp.result import Result
    from flexgrasp.scene import Scene, load_scene
    from flexgrasp.search import Models, grasp

#: public name -> the module that defines it
_LAZY = {
    "grasp": "flexgrasp.search",
    "Models": "flexgrasp.search",
    "Result": "flexgrasp.result",
    "Scene": "flexgrasp.scene",
    "load_scene": "flexgrasp.scene",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'flexgrasp' has no attribute '{name}'")


__all__ = [
    "Config",
    "ConfigError",
    "FlexgraspError",
    "MeshError",
    "ModelFileError",
    "Models",
    "Result",
    "Scene",
    "__version__",
    "grasp",
    "load_scene",
]
