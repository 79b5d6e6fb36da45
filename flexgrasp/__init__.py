"""flexgrasp: full-body humans grasping objects in scenes (FLEX, CVPR 2023).

Data flows one way: scene -> search (models, priors, geometry) -> result -> evaluation / viewer.
"""

from importlib.metadata import PackageNotFoundError, version

from flexgrasp.config import Config
from flexgrasp.errors import ConfigError, FlexgraspError, MeshError, ModelFileError

try:
    __version__ = version("flexgrasp")
except PackageNotFoundError:  # source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["Config", "ConfigError", "FlexgraspError", "MeshError", "ModelFileError", "__version__"]
