"""Where the package's data files are: ``config/`` holds the arm's URDF, the nodes' parameter files, the
scenarios and the Fast DDS profiles. Run from the source tree it is the tree's own config/, installed it
is ``<prefix>/share/impedance_learning/config`` (found through the ament index, else under sys.prefix)."""

from __future__ import annotations

import sys
from pathlib import Path

from impedance_learning.core.errors import ConfigError

PACKAGE = "impedance_learning"
SOURCE_ROOT = Path(__file__).resolve().parents[1]


def config_dir() -> Path:
    """The package's config/ directory; ConfigError if there is none."""
    source = SOURCE_ROOT / "config"
    if (source / "arm.urdf").is_file():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory(PACKAGE)) / "config"
        if (share / "arm.urdf").is_file():
            return share
    except Exception:  # AMENT_PREFIX_PATH unset or the package not in it
        pass
    share = Path(sys.prefix) / "share" / PACKAGE / "config"
    if (share / "arm.urdf").is_file():
        return share
    raise ConfigError("config", f"cannot find the package's config directory (looked in {source} and {share})")
