"""An arm as configuration: ``conf/arm/<name>.yaml`` read into :class:`ArmSpec`, and its URDF with the marker.

Every arm is a URDF from ``robots/`` plus the facts a drawing needs that a URDF does not hold: which
link the chain starts from (``base_link``) and where the marker is mounted (``flange_link`` and the
marker's offset, length and radius), the joint limits the drawing keeps to (speed and acceleration
included), the fixed links the moving ones must not touch, a home posture, the floor height, the
board pose and the camera views. :func:`marker_urdf` writes the arm's URDF with the marker added as
two links (``marker``, ``marker_tip``), and with absolute mesh paths so that the copy can live
anywhere; both the IK chain and the SAPIEN scene load that one text.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchrl_sketch.runs import repo_path

MARKER_LINK = "marker"
TIP_LINK = "marker_tip"


@dataclass(frozen=True)
class MarkerMount:
    """The marker on the flange: ``xyz``/``rpy_deg`` place the grasp point, the marker runs along its z axis.

    ``length`` grasp point to tip, ``back`` body behind the grasp point, ``radius``, ``felt_length`` the
    part of the tip without a collision shape, ``mass``; metres and kilograms.
    """

    xyz: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]
    length: float
    back: float
    radius: float
    felt_length: float
    mass: float


@dataclass(frozen=True)
class CameraView:
    """A camera at ``eye`` looking at ``target``, both in the board frame (see :meth:`ArmSpec.view_in_root`)."""

    name: str
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    fov_deg: float


@dataclass(frozen=True)
class ArmSpec:
    """One arm of ``conf/arm/``: the values of the composed ``arm`` node (units in the YAML comments)."""

    name: str
    description: str
    urdf: Path
    base_link: str
    flange_link: str
    marker: MarkerMount
    lower_deg: tuple[float, ...]
    upper_deg: tuple[float, ...]
    max_speed_deg_s: tuple[float, ...]
    max_acceleration_deg_s2: tuple[float, ...]
    home_deg: tuple[float, ...]
    fixed_links: tuple[str, ...]
    floor_z: float
    views: tuple[CameraView, ...]

    @classmethod
    def from_config(cls, arm) -> ArmSpec:
        """From the composed (validated) ``arm`` node."""
        from torchrl_sketch.config import to_container

        values = to_container(arm)
        urdf = Path(values["urdf"])
        joints = values["joints"]
        return cls(
            name=values["name"],
            description=values["description"],
            urdf=repo_path(urdf),
            base_link=values["base_link"],
            flange_link=values["flange_link"],
            marker=MarkerMount(**{k: tuple(v) if isinstance(v, list) else v for k, v in values["marker"].items()}),
            lower_deg=tuple(joints["lower_deg"]),
            upper_deg=tuple(joints["upper_deg"]),
            max_speed_deg_s=tuple(joints["max_speed_deg_s"]),
            max_acceleration_deg_s2=tuple(joints["max_acceleration_deg_s2"]),
            home_deg=tuple(values["home_deg"]),
            fixed_links=tuple(values["collision"]["fixed_links"]),
            floor_z=float(values["floor_z"]),
            views=tuple(CameraView(view["name"], tuple(view["eye"]), tuple(view["target"]), view["fov_deg"])
                        for view in values["views"]),
        )

    @property
    def max_speed(self) -> np.ndarray:
        """Joint speed limits, rad/s."""
        return np.deg2rad(self.max_speed_deg_s)

    @property
    def max_acceleration(self) -> np.ndarray:
        """Joint acceleration limits, rad/s^2."""
        return np.deg2rad(self.max_acceleration_deg_s2)

    def urdf_text(self) -> str:
        """The arm's URDF with the marker mounted (see :func:`marker_urdf`)."""
        return marker_urdf(str(self.urdf), self.flange_link, self.marker)


def _rpy_matrix(rpy) -> np.ndarray:
    roll, pitch, yaw = rpy
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


@functools.cache
def marker_urdf(urdf_path: str, flange_link: str, marker: MarkerMount) -> str:
    """The URDF at ``urdf_path`` with a marker fixed to ``flange_link`` and every mesh path made absolute.

    The marker link is a cylinder from ``back`` behind the grasp point to the tip (visual: white
    body, blue felt tip); its collision cylinder stops ``felt_length`` short of the tip, which touches
    the board. ``marker_tip`` sits on the tip with the marker's axes (z along the marker, out of it).
    """
    path = Path(urdf_path)
    tree = ET.parse(path)
    root = tree.getroot()
    if flange_link not in {link.get("name") for link in root.iter("link")}:
        raise ValueError(f"{path}: no link {flange_link!r} to mount the marker on")
    for mesh in root.iter("mesh"):
        filename = mesh.get("filename", "")
        if not Path(filename).is_absolute():
            mesh.set("filename", str((path.parent / filename).resolve()))
    body = marker.back + marker.length - marker.felt_length  # the part with a collision shape
    body_centre = (marker.length - marker.felt_length - marker.back) / 2
    felt_centre = marker.length - marker.felt_length / 2
    r = marker.radius
    ixx = marker.mass * (3 * r * r + (marker.back + marker.length) ** 2) / 12
    izz = marker.mass * r * r / 2
    xml = f"""<root>
  <material name="marker_body"><color rgba="0.95 0.95 0.95 1"/></material>
  <material name="marker_ink"><color rgba="0.05 0.05 0.6 1"/></material>
  <joint name="marker_mount" type="fixed">
    <parent link="{flange_link}"/>
    <child link="{MARKER_LINK}"/>
    <origin xyz="{' '.join(map(repr, marker.xyz))}" rpy="{' '.join(repr(math.radians(a)) for a in marker.rpy_deg)}"/>
  </joint>
  <link name="{MARKER_LINK}">
    <inertial>
      <origin xyz="0 0 {(marker.length - marker.back) / 2!r}"/>
      <mass value="{marker.mass!r}"/>
      <inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{ixx!r}" iyz="0" izz="{izz!r}"/>
    </inertial>
    <visual>
      <origin xyz="0 0 {body_centre!r}"/>
      <geometry><cylinder radius="{r!r}" length="{body!r}"/></geometry>
      <material name="marker_body"/>
    </visual>
    <visual>
      <origin xyz="0 0 {felt_centre!r}"/>
      <geometry><cylinder radius="{r / 3!r}" length="{marker.felt_length!r}"/></geometry>
      <material name="marker_ink"/>
    </visual>
    <collision>
      <origin xyz="0 0 {body_centre!r}"/>
      <geometry><cylinder radius="{r!r}" length="{body!r}"/></geometry>
    </collision>
  </link>
  <joint name="marker_tip_joint" type="fixed">
    <parent link="{MARKER_LINK}"/>
    <child link="{TIP_LINK}"/>
    <origin xyz="0 0 {marker.length!r}" rpy="0 0 0"/>
  </joint>
  <link name="{TIP_LINK}"/>
</root>"""
    for element in ET.fromstring(xml):
        if element.tag == "material" and root.find(f"material[@name='{element.get('name')}']") is not None:
            continue
        root.append(element)
    return ET.tostring(root, encoding="unicode")


def write_urdf(spec: ArmSpec, folder: Path, visuals: bool = True) -> Path:
    """The marker URDF of ``spec`` as a file in ``folder`` (for SAPIEN's loader), optionally without visuals.

    SAPIEN's URDF loader creates render materials while it parses visuals, which needs a Vulkan
    device; the collision and inertial data it keeps are all a physics-only scene uses.
    """
    root = ET.fromstring(spec.urdf_text())
    if not visuals:
        for parent in root.iter():
            for child in list(parent):
                if child.tag in ("visual", "material"):
                    parent.remove(child)
    target = Path(folder) / f"{spec.name}_marker.urdf"
    ET.ElementTree(root).write(target)
    return target
