"""Write the mesh-free URDF files shipped in ``jaxbiman/arms/data`` from example-robot-data.

Usage: ``python tests/data/make_mesh_free_urdf.py PATH/TO/example-robot-data``

Keeps every link's ``<inertial>`` and every joint's origin, parent, child, axis, limit and
dynamics; drops visual and collision geometry, materials, transmissions, Gazebo and safety
controller tags, so the files need no meshes. The numbers are copied unchanged.
"""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

OUT = Path(__file__).resolve().parents[2] / "jaxbiman" / "arms" / "data"

SOURCES = {
    "panda.urdf": ("robots/panda_description/urdf/panda.urdf",
                   "Franka Emika Panda, franka_ros/franka_description (Apache License 2.0)"),
    "ur5.urdf": ("robots/ur_description/urdf/ur5_robot.urdf",
                 "Universal Robots UR5, ros-industrial/universal_robot ur_description "
                 "(BSD licence)"),
}
KEEP_JOINT = {"origin", "parent", "child", "axis", "limit", "dynamics", "mimic"}


def strip(text: str) -> ET.Element:
    root = ET.fromstring(text)
    for child in list(root):
        if child.tag not in ("link", "joint"):
            root.remove(child)
    for link in root.findall("link"):
        for child in list(link):
            if child.tag != "inertial":
                link.remove(child)
    for joint in root.findall("joint"):
        for child in list(joint):
            if child.tag not in KEEP_JOINT:
                joint.remove(child)
    return root


def main(repo: str) -> None:
    commit = subprocess.run(["git", "-C", repo, "rev-parse", "HEAD"], capture_output=True,
                            text=True, check=False).stdout.strip() or "unknown"
    for name, (path, what) in SOURCES.items():
        text = (Path(repo) / path).read_text() if (Path(repo) / path).exists() else \
            subprocess.run(["git", "-C", repo, "show", f"HEAD:{path}"], capture_output=True,
                           text=True, check=True).stdout
        root = strip(text)
        ET.indent(root, space="  ")
        header = (f"<?xml version=\"1.0\"?>\n<!-- {what}.\n     Mesh-free copy of "
                  f"example-robot-data (BSD-3-Clause, Gepetto) {path} at commit {commit},\n"
                  f"     written by tests/data/make_mesh_free_urdf.py: geometry, materials and "
                  f"controller tags removed, numbers unchanged. -->\n")
        (OUT / name).write_text(header + ET.tostring(root, encoding="unicode") + "\n")
        print("wrote", OUT / name)


if __name__ == "__main__":
    main(sys.argv[1])
