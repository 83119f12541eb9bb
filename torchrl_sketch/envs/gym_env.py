"""A single-environment Gymnasium view of :class:`SketchEnv`, registered as ``torchrl_sketch/Sketch-v0``.

For tools that speak Gymnasium (baselines, env checkers, notebooks): one pen, unpacked 0/1 uint8
images, the same dynamics and rewards as the batched TorchRL environment it wraps.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict, TensorDictBase

from torchrl_sketch import canvas
from torchrl_sketch.data import (DEFAULT_TEST_FRACTION, PAPER_CATEGORIES, PAPER_TRAIN_SIZE, build_references,
                                 paper_train_drawings)
from torchrl_sketch.envs.sketch_env import SketchEnv, Theta

GYM_ID = "torchrl_sketch/Sketch-v0"


def paper_references(
    data_root: str | Path | None = None, train_size: int = PAPER_TRAIN_SIZE, test_fraction: float = DEFAULT_TEST_FRACTION, seed: int = 0
) -> TensorDict:
    """References of the paper's balanced training set (8 categories), indexed in the 13-category order.

    The defaults are those of ``conf/data/quickdraw.yaml`` (Table 2's 3000 sketches fit the
    400-per-category development files with 5% held out).
    """
    drawings = paper_train_drawings(data_root, train_size=train_size, seed=seed, test_fraction=test_fraction)
    return build_references(drawings, PAPER_CATEGORIES)


class SketchGymEnv(gym.Env):
    """One sketching pen as a ``gymnasium.Env``.

    Observations: ``"canvas"`` and ``"reference"`` uint8 ``[M, M]`` in {0, 1} (``image[y, x]``),
    ``"pen"`` int64 ``[2]`` ``(x, y)``, ``"pen_down"`` int8 {0, 1}, ``"step"`` int64 ``[1]``.
    Actions: ``Discrete(242)`` (see :func:`torchrl_sketch.canvas.decode_action`). ``info`` carries the
    blank-normalised ``"similarity"`` and the reference ``"category"``. The episode terminates after
    ``total_strokes`` steps. Without ``references`` the paper's training set is loaded from the data
    root. The pixel reward spans the whole episode unless a classifier ``theta`` is given.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        references: TensorDictBase | None = None,
        pixel_strokes: int | None = None,
        total_strokes: int = 150,
        similarity_scale: float = 1000.0,
        step_penalty: float = 0.02,
        slow_threshold: int = 5,
        theta: Theta | None = None,
        canvas_size: int = canvas.CANVAS_SIZE,
        data_root: str | Path | None = None,
        train_size: int = PAPER_TRAIN_SIZE,
        test_fraction: float = DEFAULT_TEST_FRACTION,
    ):
        if references is None:
            references = paper_references(data_root, train_size, test_fraction)
        if pixel_strokes is None:
            pixel_strokes = total_strokes if theta is None else 100
        self.env = SketchEnv(
            references,
            batch_size=1,
            pixel_strokes=pixel_strokes,
            total_strokes=total_strokes,
            similarity_scale=similarity_scale,
            step_penalty=step_penalty,
            slow_threshold=slow_threshold,
            theta=theta,
            seed=0,
            canvas_size=canvas_size,
        )
        self.canvas_size = canvas_size
        image = spaces.Box(0, 1, (canvas_size, canvas_size), dtype=np.uint8)
        self.observation_space = spaces.Dict(
            {
                "canvas": image,
                "reference": image,
                "pen": spaces.Box(0, canvas_size - 1, (2,), dtype=np.int64),
                "pen_down": spaces.Discrete(2),
                "step": spaces.Box(0, total_strokes, (1,), dtype=np.int64),
            }
        )
        self.action_space = spaces.Discrete(SketchEnv.NUM_ACTIONS)
        self._state: TensorDictBase | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(seed)
        self._state = self.env.reset()
        return self._convert(self._state), self._info(self._state)

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an int in [0, {SketchEnv.NUM_ACTIONS}), got {action!r}")
        self._state.set("action", torch.tensor([int(action)], dtype=torch.int64))
        result = self.env.step(self._state)["next"]
        self._state = result.exclude("reward", "done", "terminated", "truncated")
        observation = self._convert(result)
        return (
            observation,
            float(result["reward"]),
            bool(result["terminated"]),
            bool(result["truncated"]),
            self._info(result),
        )

    def _convert(self, td: TensorDictBase) -> dict[str, Any]:
        size = self.canvas_size
        return {
            "canvas": canvas.unpack_canvas(td["canvas"][0], size).numpy(),
            "reference": canvas.unpack_canvas(td["reference"][0], size).numpy(),
            "pen": td["pen"][0].numpy().copy(),
            "pen_down": int(td["pen_down"][0, 0]),
            "step": td["step_count"][0].numpy().copy(),
        }

    @staticmethod
    def _info(td: TensorDictBase) -> dict[str, Any]:
        return {"similarity": float(td["similarity"][0, 0]), "category": int(td["category"][0, 0])}


def register() -> None:
    """Register ``torchrl_sketch/Sketch-v0`` once, so ``gymnasium.make`` can build it."""
    if GYM_ID not in gym.registry:
        gym.register(id=GYM_ID, entry_point="torchrl_sketch.envs.gym_env:SketchGymEnv")
