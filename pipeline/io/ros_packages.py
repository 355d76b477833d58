"""ROS packages found without ROS: ``$(find pkg)`` and ``package://pkg/...`` on a search path.

A ROS package is a folder holding a ``package.xml`` whose ``<name>`` is the package's
name (the folder may be named differently: ``robotiq_2f85/`` holds
``robotiq_description``). ``find_ros_package`` looks for it below each folder of a
search path, the way ``ROS_PACKAGE_PATH`` is crawled: depth first, sorted, not below a
package, at most ``MAX_CRAWL_DEPTH`` levels deep.

The search path (``package_search_path``) is, in order: the configured folders, the
``ROS_PACKAGE_PATH`` entries, the ``share/`` folders of ``AMENT_PREFIX_PATH`` /
``COLCON_PREFIX_PATH``, and last the stand-ins bundled with homegrasp
(``ros_stand_ins/``): one-file packages that robot descriptions include only for a
constant or a colour (``pal_urdf_utils``: ``deg_to_rad``, materials). An installed
package of the same name comes first and wins.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path

__all__ = ["ROS_PACKAGE_PATH_VARS", "STAND_INS", "PackageNotFound", "package_search_path", "find_ros_package",
           "resolve_package_uri"]

ROS_PACKAGE_PATH_VARS = ("ROS_PACKAGE_PATH",)
ROS_PREFIX_PATH_VARS = ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH")
STAND_INS = Path(__file__).resolve().parent / "ros_stand_ins"
MAX_CRAWL_DEPTH = 6


class PackageNotFound(FileNotFoundError):
    """A ROS package named by ``$(find pkg)`` or ``package://pkg`` is on no folder of the search path."""


def package_search_path(folders: tuple[str, ...] | list[str] = (), environ: dict[str, str] | None = None
                        ) -> tuple[Path, ...]:
    """The folders to look for ROS packages in, in order: ``folders`` (config), the
    ``ROS_PACKAGE_PATH`` entries, ``<prefix>/share`` of ``AMENT_PREFIX_PATH`` /
    ``COLCON_PREFIX_PATH``, then homegrasp's stand-ins. Duplicates are dropped."""
    env = os.environ if environ is None else environ
    out: list[Path] = [Path(p) for p in folders]
    for var in ROS_PACKAGE_PATH_VARS:
        out += [Path(p) for p in env.get(var, "").split(os.pathsep) if p]
    for var in ROS_PREFIX_PATH_VARS:
        out += [Path(p) / "share" for p in env.get(var, "").split(os.pathsep) if p]
    out.append(STAND_INS)
    return tuple(dict.fromkeys(out))


def _package_name(manifest: Path) -> str | None:
    try:
        node = ET.parse(manifest).getroot().find("name")
    except (ET.ParseError, OSError):
        return None
    return node.text.strip() if node is not None and node.text else None


@lru_cache(maxsize=256)
def _packages_below(folder: Path) -> dict[str, Path]:
    """{package name: folder} of every package below ``folder`` (the first of a name wins)."""
    found: dict[str, Path] = {}

    def crawl(d: Path, depth: int) -> None:
        manifest = d / "package.xml"
        if manifest.is_file():
            name = _package_name(manifest)
            if name:
                found.setdefault(name, d)
            return  # packages do not nest
        if depth >= MAX_CRAWL_DEPTH:
            return
        try:
            children = sorted(c for c in d.iterdir() if c.is_dir() and not c.name.startswith("."))
        except OSError:
            return
        for c in children:
            crawl(c, depth + 1)

    crawl(folder, 0)
    return found


def find_ros_package(name: str, search: tuple[Path, ...]) -> Path:
    """The folder of ROS package ``name``: the first folder of ``search`` (``package_search_path``)
    that holds it. Raises PackageNotFound naming the package and the folders tried."""
    for folder in search:
        p = Path(folder).resolve()
        if p.is_dir():
            hit = _packages_below(p).get(name)
            if hit is not None:
                return hit
    tried = ", ".join(str(f) for f in search if Path(f) != STAND_INS) or "none"
    raise PackageNotFound(f"ROS package {name!r} not found (searched: {tried}; set gripper.search_path "
                          "or ROS_PACKAGE_PATH to a folder holding its package.xml)")


def resolve_package_uri(uri: str, search: tuple[Path, ...]) -> Path:
    """``package://pkg/rest`` -> ``<folder of pkg>/rest`` (the file need not exist)."""
    rel = uri.strip()[len("package://"):]
    name, _, rest = rel.partition("/")
    return find_ros_package(name, search) / rest
