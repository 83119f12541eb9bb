"""An arm as a pytorch-kinematics chain, and a batched IK solver for whole sketches.

The solver treats a sketch as one batch: every end-effector target of the path is solved at once
with damped least-squares (Levenberg-Marquardt) steps on the marker-tip position, plus a soft cone
constraint that keeps the marker within ``max_tilt_deg`` of the board normal (rotation about the
marker axis is free, so the arm keeps two redundant degrees of freedom). All targets start from one
carefully solved seed (the first target, multi-start), which keeps neighbouring solutions on the same
branch; targets that have not converged are then restarted from their converged neighbour and
iterated again (sweeps along the path). Joint limits are enforced by projected steps. A target that
still misses is reported by index and distance (:class:`UnreachableWaypointsError`), never returned
as a silently wrong pose.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import pytorch_kinematics as pk
import torch

from torchrl_sketch.robot.arm import TIP_LINK, ArmSpec


@functools.cache
def _load_chain(urdf_text: str, base_link: str, end_link: str, dtype: torch.dtype) -> pk.SerialChain:
    return pk.build_serial_chain_from_urdf(urdf_text.encode(), end_link, base_link).to(dtype=dtype)


class Arm:
    """The serial chain of an arm (``conf/arm/<name>.yaml``) from its base link to the marker tip.

    ``lower``/``upper`` are the arm config's joint limits (rad), in the chain's joint order, and
    ``home`` its home posture; ``end_link`` may name another link of the chain (the flange, say).
    """

    def __init__(self, spec: ArmSpec, end_link: str = TIP_LINK, dtype: torch.dtype = torch.float64):
        self.spec = spec
        self.chain = _load_chain(spec.urdf_text(), spec.base_link, end_link, dtype)
        self.end_link = end_link
        self.dtype = dtype
        self.joint_names: list[str] = self.chain.get_joint_parameter_names()
        if len(self.joint_names) != len(spec.lower_deg):
            raise ValueError(f"arm={spec.name}: {spec.urdf} has {len(self.joint_names)} joints from {spec.base_link} "
                             f"to {end_link}, the arm config limits {len(spec.lower_deg)}")
        self.lower = torch.deg2rad(torch.tensor(spec.lower_deg, dtype=dtype))
        self.upper = torch.deg2rad(torch.tensor(spec.upper_deg, dtype=dtype))
        self.home = torch.deg2rad(torch.tensor(spec.home_deg, dtype=dtype))

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """End-link poses ``[B, 4, 4]`` in the base frame for joint angles ``q`` ``[B, dof]`` (rad)."""
        return self.chain.forward_kinematics(torch.as_tensor(q, dtype=self.dtype).reshape(-1, self.dof)).get_matrix()

    def jacobian(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Geometric Jacobian ``[B, 6, dof]`` (linear rows first, base frame) and end-link poses ``[B, 4, 4]``."""
        return self.chain.jacobian(q, ret_eef_pose=True)


@dataclass(frozen=True)
class IKConfig:
    """Settings of :func:`solve_path`; the values are ``robot.ik`` of ``conf/robot/kinematic.yaml``.

    ``max_tilt_deg``: the marker axis may lean this far from the board normal, free inside the cone;
    ``position_tolerance`` (m) and ``tilt_tolerance_deg``: a target missed by more is unreachable;
    ``iterations`` LM iterations per sweep, ``sweeps`` restarts of unconverged targets from their
    converged neighbour; ``damping`` the LM lambda (m); ``max_step_rad`` the per-iteration joint step
    cap; ``tilt_weight`` metres per radian of cone violation in the residual; ``posture_gain`` the
    null-space pull towards the seed / path neighbours; ``smoothing_iterations`` final passes that
    even out joint steps; ``seed_restarts`` random starts for the first target, drawn with ``seed``;
    ``on_unreachable``: ``"raise"`` (:class:`UnreachableWaypointsError`) or ``"warn"``.
    """

    max_tilt_deg: float
    position_tolerance: float
    tilt_tolerance_deg: float
    iterations: int
    sweeps: int
    damping: float
    max_step_rad: float
    tilt_weight: float
    posture_gain: float
    smoothing_iterations: int
    seed_restarts: int
    seed: int
    on_unreachable: str


@dataclass
class IKResult:
    """Joint trajectory for a target path and how well each target is met.

    ``q`` ``[N, dof]`` rad; ``position_error`` ``[N]`` m (tip to target); ``tilt_deg`` ``[N]`` angle of
    the marker axis from the board normal; ``orientation_error_deg`` ``[N]`` excess over the cone;
    ``reachable`` ``[N]`` bool; ``max_joint_step_deg`` the largest change of any joint between
    neighbouring targets (a branch flip would show up here).
    """

    q: torch.Tensor
    position_error: torch.Tensor
    tilt_deg: torch.Tensor
    orientation_error_deg: torch.Tensor
    reachable: torch.Tensor
    max_joint_step_deg: float
    iterations: int

    @property
    def max_position_error(self) -> float:
        return float(self.position_error.detach().max()) if len(self.position_error) else 0.0


class UnreachableWaypointsError(ValueError):
    """Raised when IK cannot meet some targets; ``indices`` and ``miss_mm`` say which and by how much."""

    def __init__(self, indices: list[int], miss_mm: list[float], tilt_excess_deg: list[float], arm: str = "the arm"):
        self.indices, self.miss_mm, self.tilt_excess_deg = indices, miss_mm, tilt_excess_deg
        shown = ", ".join(
            f"#{i}: {m:.1f} mm" + (f" (marker {t:.1f} deg outside the tilt cone)" if t > 0 else "")
            for i, m, t in list(zip(indices, miss_mm, tilt_excess_deg))[:10]
        )
        more = f" and {len(indices) - 10} more" if len(indices) > 10 else ""
        super().__init__(
            f"{len(indices)} waypoint(s) unreachable by {arm}: {shown}{more}. Move the board (arm.board.centre / "
            "arm.board.normal, or board=auto) or shrink the drawing (robot.gridmap.cell_size)."
        )


def _residuals(arm: Arm, q, targets, approach, cos_max, config: IKConfig):
    """Task residual ``[B, 4]`` (position error, weighted cone violation), its Jacobian ``[B, 4, dof]`` and the
    cone violation ``[B]`` in radians."""
    J, pose = arm.jacobian(q)
    position, tool_z = pose[:, :3, 3], pose[:, :3, 2]
    cos_tilt = (tool_z * approach).sum(-1).clamp(-1.0, 1.0)
    tilt = torch.acos(cos_tilt)
    excess = (tilt - math.acos(cos_max)).clamp_min(0.0)
    axis = torch.linalg.cross(tool_z, approach)
    axis = axis / axis.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    # d(tilt)/dq = -axis^T J_w; rows vanish inside the cone, so orientation is free there
    tilt_row = -(axis.unsqueeze(1) @ J[:, 3:]) * (excess > 0).unsqueeze(-1).unsqueeze(-1)
    jac = torch.cat([J[:, :3], config.tilt_weight * tilt_row], dim=1)
    residual = torch.cat([targets - position, -config.tilt_weight * excess.unsqueeze(-1)], dim=1)
    return residual, jac, excess


def _lm_iterations(arm, q, targets, approach, config: IKConfig, active: torch.Tensor, posture=None, smooth: bool = False):
    """Damped least-squares steps on the rows of ``q`` marked ``active``.

    The redundant motions (the null space of the task, which includes tilting inside the cone) pull
    each row towards ``posture`` (the seed), or with ``smooth`` towards the mean of its two path
    neighbours, which removes joint jumps between neighbouring waypoints without touching the tip.
    Without ``smooth`` converged rows stop early.
    """
    cos_max = math.cos(math.radians(config.max_tilt_deg))
    eye4, eye_dof = torch.eye(4, dtype=q.dtype), torch.eye(arm.dof, dtype=q.dtype)
    done_pos = 0.1 * config.position_tolerance
    iterations = 0
    rows = torch.nonzero(active).squeeze(1)
    for _ in range(config.smoothing_iterations if smooth else config.iterations):
        # only the rows still moving are computed: the converged ones of a large batch cost nothing
        q_rows = q[rows]
        residual, jac, excess = _residuals(arm, q_rows, targets[rows], approach[rows], cos_max, config)
        if not smooth:
            moving = ~((residual[:, :3].norm(dim=-1) < done_pos) & (excess < math.radians(0.05)))
            rows, q_rows, residual, jac = rows[moving], q_rows[moving], residual[moving], jac[moving]
        if len(rows) == 0:
            break
        iterations += 1
        jjt_inv_j = torch.linalg.solve(jac @ jac.mT + (config.damping**2) * eye4, jac)
        dq = (jjt_inv_j.mT @ residual.unsqueeze(-1)).squeeze(-1)
        if smooth:
            padded = torch.cat([q[:1], q, q[-1:]])
            posture = 0.5 * (padded[:-2] + padded[2:])
        if posture is not None:
            target_posture = posture[rows] if posture.dim() == 2 else posture
            null_space = eye_dof - jac.mT @ jjt_inv_j
            dq = dq + config.posture_gain * (null_space @ (target_posture - q_rows).unsqueeze(-1)).squeeze(-1)
        scale = (config.max_step_rad / dq.abs().amax(-1, keepdim=True).clamp_min(1e-12)).clamp(max=1.0)
        q = q.index_copy(0, rows, torch.maximum(torch.minimum(q_rows + dq * scale, arm.upper), arm.lower))
    return q, iterations


def _evaluate(arm, q, targets, approach, config: IKConfig):
    pose = arm.forward(q)
    position_error = (pose[:, :3, 3] - targets).norm(dim=-1)
    tilt = torch.rad2deg(torch.acos((pose[:, :3, 2] * approach).sum(-1).clamp(-1.0, 1.0)))
    excess = (tilt - config.max_tilt_deg).clamp_min(0.0)
    reachable = (position_error <= config.position_tolerance) & (excess <= config.tilt_tolerance_deg)
    return position_error, tilt, excess, reachable


def solve_seed(arm: Arm, target: torch.Tensor, approach: torch.Tensor, config: IKConfig) -> tuple[torch.Tensor, bool]:
    """A well-conditioned solution for one target: the converged random start farthest from the joint limits.

    Returns the joint angles and whether they meet the target.
    """
    generator = torch.Generator().manual_seed(config.seed)
    span = arm.upper - arm.lower
    starts = arm.lower + span * torch.rand(config.seed_restarts, arm.dof, generator=generator, dtype=arm.dtype)
    starts[0] = arm.home
    targets = target.expand(config.seed_restarts, 3)
    approaches = approach.expand(config.seed_restarts, 3)
    q, _ = _lm_iterations(arm, starts, targets, approaches, config, torch.ones(len(starts), dtype=torch.bool))
    error, _, _, reachable = _evaluate(arm, q, targets, approaches, config)
    margin = torch.minimum(q - arm.lower, arm.upper - q).div(span).amin(-1)
    score = torch.where(reachable, margin, -1.0 - error)
    best = int(score.argmax())
    return q[best], bool(reachable[best])


def solve_path(
    arm: Arm,
    targets: torch.Tensor,
    approach: torch.Tensor,
    config: IKConfig,
    seed_q: torch.Tensor | None = None,
) -> IKResult:
    """Joint angles that put the marker tip on every target of a path, all targets in one batch.

    ``targets`` ``[N, 3]`` tip positions in the root frame; ``approach`` ``[3]`` or ``[N, 3]`` the
    direction the marker should point (into the board, i.e. minus the board normal). ``seed_q``
    optionally replaces the multi-start seed. The iterations are plain torch operations, so the
    solution is differentiable with respect to ``targets`` (unrolled). Unreachable targets raise
    :class:`UnreachableWaypointsError` (or warn, with ``config.on_unreachable = "warn"``).
    """
    targets = torch.as_tensor(targets, dtype=arm.dtype).reshape(-1, 3)
    if len(targets) == 0:
        raise ValueError("solve_path needs at least one target")
    approach = torch.as_tensor(approach, dtype=arm.dtype).reshape(-1, 3)
    approach = (approach / approach.norm(dim=-1, keepdim=True)).expand(len(targets), 3)
    if config.on_unreachable not in ("raise", "warn"):
        raise ValueError(f"on_unreachable must be 'raise' or 'warn', got {config.on_unreachable!r}")
    if seed_q is None:
        seed_q = _path_seed(arm, targets, approach, config)
    seed_q = seed_q.to(arm.dtype)
    q = seed_q.expand(len(targets), arm.dof).clone()
    everything = torch.ones(len(targets), dtype=torch.bool)
    q, iterations = _lm_iterations(arm, q, targets, approach, config, everything, posture=seed_q)
    for _ in range(config.sweeps):
        _, _, _, reachable = _evaluate(arm, q, targets, approach, config)
        if bool(reachable.all()):
            break
        q = _restart_from_neighbours(q, reachable)
        q, extra = _lm_iterations(arm, q, targets, approach, config, ~reachable, posture=seed_q)
        iterations += extra
    if len(targets) > 2 and config.smoothing_iterations:
        q, extra = _lm_iterations(arm, q, targets, approach, config, everything, smooth=True)
        iterations += extra
    position_error, tilt, excess, reachable = _evaluate(arm, q, targets, approach, config)
    steps = (q[1:] - q[:-1]).detach().abs()
    result = IKResult(
        q=q,
        position_error=position_error,
        tilt_deg=tilt,
        orientation_error_deg=excess,
        reachable=reachable,
        max_joint_step_deg=float(torch.rad2deg(steps.max())) if len(steps) else 0.0,
        iterations=iterations,
    )
    if not bool(reachable.all()):
        failed = torch.nonzero(~reachable).flatten()
        error = UnreachableWaypointsError(
            failed.tolist(), (position_error[failed] * 1e3).detach().tolist(), excess[failed].detach().tolist(),
            arm.spec.description,
        )
        if config.on_unreachable == "raise":
            raise error
        warnings.warn(str(error), stacklevel=2)
    return result


def _path_seed(arm: Arm, targets: torch.Tensor, approach: torch.Tensor, config: IKConfig) -> torch.Tensor:
    """Seed from the first target; if that one is out of reach, from the other target nearest the path's centroid."""
    seed_q, reached = solve_seed(arm, targets[0], approach[0], config)
    if not reached and len(targets) > 1:
        central = 1 + int((targets[1:] - targets.mean(0)).norm(dim=-1).argmin())
        seed_q, _ = solve_seed(arm, targets[central], approach[central], config)
    return seed_q


def _restart_from_neighbours(q: torch.Tensor, reachable: torch.Tensor) -> torch.Tensor:
    """Each unconverged row takes the solution of the nearest converged row before it (else after it)."""
    index = torch.arange(len(q))
    good = torch.where(reachable, index, -1)
    previous = torch.cummax(good, 0).values
    following = torch.flip(torch.cummin(torch.flip(torch.where(reachable, index, len(q)), [0]), 0).values, [0])
    source = torch.where(previous >= 0, previous, following)
    source = torch.where(source < len(q), source, index)
    return torch.where(reachable.unsqueeze(-1), q, q[source])
