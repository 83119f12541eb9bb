"""TEO draws: the cartesian gridmap (Eq. 7), IK on the right arm, and SAPIEN execution with ink.

``gridmap`` maps canvas waypoints to marker-tip targets on a whiteboard in TEO's root frame,
``kinematics`` solves every target of a sketch in one batch with a pytorch-kinematics chain built
from ``robots/teo/teo.urdf``, ``scene`` follows the joint trajectory in SAPIEN, records the ink and
the arm's contacts and films two camera views, ``tracking`` measures the tip against the commanded
path in millimetres, ``outputs`` writes plots, SVG, CSV, video and a contact sheet.
``torchrl_sketch.execute`` chains them.
"""

from torchrl_sketch.robot.gridmap import Gridmap, Whiteboard, pen_path
from torchrl_sketch.robot.kinematics import IKConfig, IKResult, TeoArm, UnreachableWaypointsError, solve_path

__all__ = ["Gridmap", "IKConfig", "IKResult", "TeoArm", "UnreachableWaypointsError", "Whiteboard", "pen_path", "solve_path"]
