"""An arm draws: the cartesian gridmap (Eq. 7), IK, a timed joint trajectory and SAPIEN execution with ink.

``arm`` reads an arm of ``conf/arm/`` (URDF, marker mount, limits, collision links, views) and
mounts the marker on its URDF, ``gridmap`` maps canvas waypoints to marker-tip targets on a
whiteboard in the arm's base frame, ``board`` searches a board pose the arm reaches (``board=auto``),
``kinematics`` solves every target of a sketch in one batch with a pytorch-kinematics chain,
``trajectory`` times the joint path within the arm's speed and acceleration limits, ``scene``
follows it in SAPIEN, records the ink and the arm's contacts and films two camera views,
``tracking`` measures the tip against the commanded path in millimetres, ``outputs`` writes plots,
SVG, CSV, video and a contact sheet. ``setup.build`` makes all of it from the composed config once
and ``backends`` runs it (``robot=kinematic`` or ``robot=sapien``).
"""

from torchrl_sketch.robot.arm import ArmSpec
from torchrl_sketch.robot.gridmap import Gridmap, Whiteboard, pen_path
from torchrl_sketch.robot.kinematics import Arm, IKConfig, IKResult, UnreachableWaypointsError, solve_path

__all__ = ["Arm", "ArmSpec", "Gridmap", "IKConfig", "IKResult", "UnreachableWaypointsError", "Whiteboard", "pen_path",
           "solve_path"]
