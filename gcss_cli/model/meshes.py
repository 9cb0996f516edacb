"""Where a URDF's meshes are on disk: the folders `package://` URIs resolve in, and the
visual meshes of a URDF found and missing there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class MeshLookup:
    """Where the visual meshes of a URDF are (`find_meshes`)."""

    package_path: list[str]  # folders that hold the meshes' packages, for ROS_PACKAGE_PATH
    found: int  # visual meshes found on disk
    missing: list[str]  # mesh file names, as written in the URDF, found nowhere


def default_package_dirs() -> list[Path]:
    """Folders searched for `package://` meshes after `robot.package_dirs`: the entries of
    ROS_PACKAGE_PATH, then example-robot-data's share folder.
    """
    import os
    import sysconfig

    dirs = [Path(d) for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    try:
        dirs.append(Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share")
    except KeyError:
        pass
    return dirs


def find_meshes(urdf: Path, package_dirs: Sequence[str | Path] = ()) -> MeshLookup:
    """Look up the visual meshes of `urdf` on disk.

    `package://PKG/REST` is `DIR/PKG/REST` for DIR among `package_dirs`, ROS_PACKAGE_PATH,
    example-robot-data's share folder and the URDF's own ancestor folders (a DIR named PKG
    itself is the package: `DIR/REST`); `file://` and plain paths are taken relative to the
    URDF's folder. An unreadable URDF has no meshes here (loading it reports the error).
    """
    import xml.etree.ElementTree as ET

    urdf = Path(urdf).resolve()
    try:
        names = [m.get("filename", "") for m in ET.parse(urdf).getroot().iterfind(".//visual/geometry/mesh")]
    except (OSError, ET.ParseError):
        return MeshLookup([], 0, [])
    search = [Path(d).expanduser().resolve() for d in package_dirs] + default_package_dirs() + list(urdf.parents)
    package_path: list[str] = []
    missing: list[str] = []
    found = 0
    for name in dict.fromkeys(names):
        if name.startswith("package://"):
            pkg, _, rest = name[len("package://"):].partition("/")
            hit = next((d for d in search if (d / pkg / rest).is_file()), None)
            if hit is None:  # a folder named like the package is the package
                pkg_dir = next((d for d in search if d.name == pkg and (d / rest).is_file()), None)
                hit = pkg_dir.parent if pkg_dir is not None else None
            if hit is not None and str(hit) not in package_path:
                package_path.append(str(hit))
            ok = hit is not None
        else:
            path = Path(name.removeprefix("file://"))
            ok = (path if path.is_absolute() else urdf.parent / path).is_file()
        found += ok
        if not ok:
            missing.append(name)
    return MeshLookup(package_path, found, missing)
