"""Many pens as one ``gymnasium.vector.VectorEnv``, backed by one batched :class:`SketchEnv`.

``gymnasium.make_vec("torchrl_sketch/Sketch-v0", num_envs=N)`` builds it (``vectorization_mode=
"vector_entry_point"``, the default for this id): a single tensor-batched environment steps all
``N`` pens at once, where Gymnasium's ``SyncVectorEnv`` would loop over ``N`` Python environments.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from tensordict import TensorDictBase

from torchrl_sketch.envs.gym_env import batched_env, observation_space, reset_options, unpack_images
from torchrl_sketch.envs.render import HumanWindow, frame_grid, sketch_frames
from torchrl_sketch.envs.sketch_env import SketchEnv


class SketchVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` sketching pens stepped together, with NumPy observations and Gymnasium 1.x autoreset.

    **Spaces:** ``single_observation_space`` and ``single_action_space`` are those of
    :class:`torchrl_sketch.envs.gym_env.SketchGymEnv`; ``observation_space`` batches them (images
    ``[N, M, M]``, ``"pen_down"`` int64 ``[N]``), ``action_space`` is ``MultiDiscrete([242] * N)``.
    The ``"reference"`` images do not change during an episode and are one read-only array for all
    of its steps (unpacking them every step would cost as much as the step itself at ``N = 1024``).
    ``step`` returns float64 rewards and bool ``terminated`` / ``truncated`` ``[N]``; ``info`` holds
    ``"similarity"``, ``"category"`` and ``"reference_id"`` arrays ``[N]`` and ``"action_mask"`` int8
    ``[N, 242]`` (as the one-pen view's), each with its ``"_key"``
    mask (all true), as Gymnasium's vector envs do.

    **Autoreset:** next-step (``AutoresetMode.NEXT_STEP``, Gymnasium's default). The step that ends
    an episode returns its last observation with ``terminated`` true; the following ``step`` ignores
    its actions, starts new episodes and returns their first observations with reward 0 and
    ``terminated`` false (and the reset's ``info``). Every pen starts together at ``reset()`` and
    episodes last exactly ``total_strokes`` steps, so all pens end, and restart, on the same step.

    **Seeding:** ``reset(seed=s)`` seeds the one generator that draws every pen's reference, so
    the same seed gives the same episodes as ``SketchEnv(..., seed=s)`` with the same actions.
    ``options={"reference_index": rows}`` picks the references (an int or one per pen).

    **Rendering:** ``render_mode="rgb_array"``: ``render()`` returns one image, a grid of the first
    ``render_envs`` pens' pictures (:func:`torchrl_sketch.envs.render.sketch_frames`); ``"human"``
    shows that grid in a matplotlib window.

    Keyword ``settings`` are those of :func:`torchrl_sketch.envs.gym_env.batched_env`, ``device``
    included (observations are copied to NumPy every step).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 30, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        references: TensorDictBase | None = None,
        render_mode: str | None = None,
        render_scale: int = 2,
        render_envs: int = 16,
        **settings: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.env = batched_env(num_envs, references, **settings)
        self.num_envs = num_envs
        self.canvas_size = self.env.canvas_size
        self.render_mode, self.render_scale, self.render_envs = render_mode, render_scale, min(render_envs, num_envs)
        self.single_observation_space = observation_space(self.canvas_size, self.env.total_strokes)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.single_action_space = spaces.Discrete(SketchEnv.NUM_ACTIONS)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._episodes_over: bool | None = None  # None: not reset yet
        self._references: tuple[torch.Tensor | None, np.ndarray | None] = (None, None)  # packed, unpacked
        self._window = HumanWindow("torchrl_sketch vector env", self.metadata["render_fps"]) if render_mode == "human" else None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise TypeError(f"seed must be one int (one generator draws every pen's reference), got {seed!r}")
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(int(seed))
        self.env.reset(reset_options(options, self.num_envs, self.env.device))
        self._episodes_over = False
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info()

    def step(self, actions):
        if self._episodes_over is None:
            raise RuntimeError("call reset() before step()")
        actions = self._checked(actions)
        if self._episodes_over:  # next-step autoreset: this step starts new episodes
            self.env.reset()
            rewards, terminated = np.zeros(self.num_envs), np.zeros(self.num_envs, dtype=bool)
        else:
            reward, done = self.env.advance(torch.from_numpy(actions).to(self.env.device))
            rewards = reward.reshape(-1).cpu().numpy().astype(np.float64)
            terminated = done.reshape(-1).cpu().numpy()
        self._episodes_over = bool(terminated.all())
        if self.render_mode == "human":
            self.render()
        return self._observation(), rewards, terminated, np.zeros(self.num_envs, dtype=bool), self._info()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() needs render_mode='rgb_array' or 'human' at construction, e.g. gymnasium.make_vec(..., render_mode='rgb_array')")
            return None
        episode, shown, size = self.env.episode, self.render_envs, self.canvas_size
        frames = sketch_frames(
            unpack_images(episode.canvas[:shown], size),
            unpack_images(episode.reference[:shown], size),
            episode.pen[:shown].cpu().numpy(),
            episode.pen_down[:shown, 0].cpu().numpy(),
            self.render_scale,
        )
        grid = frame_grid(frames)
        if self.render_mode == "human":
            self._window.show(grid)
            return None
        return grid

    def close_extras(self, **kwargs: Any) -> None:
        if self._window is not None:
            self._window.close()

    def _checked(self, actions) -> np.ndarray:
        """Actions as int64 ``[N]`` in ``[0, NUM_ACTIONS)``, or a clear error."""
        array = np.asarray(actions)
        if array.shape != (self.num_envs,) or not np.issubdtype(array.dtype, np.integer):
            raise ValueError(f"actions must be integers of shape ({self.num_envs},), got {array.dtype} {array.shape}")
        if array.min() < 0 or array.max() >= SketchEnv.NUM_ACTIONS:
            raise ValueError(
                f"actions must lie in [0, {SketchEnv.NUM_ACTIONS}), got values in [{array.min()}, {array.max()}]"
            )
        return np.ascontiguousarray(array, dtype=np.int64)

    def _observation(self) -> dict[str, np.ndarray]:
        episode, size = self.env.episode, self.canvas_size
        if self._references[0] is not episode.reference:  # new episodes: unpack their references once
            images = unpack_images(episode.reference, size)
            images.flags.writeable = False
            self._references = (episode.reference, images)
        return {
            "canvas": unpack_images(episode.canvas, size),
            "reference": self._references[1],
            "pen": episode.pen.cpu().numpy().copy(),
            "pen_down": episode.pen_down.reshape(-1).cpu().numpy().astype(np.int64),
            "step": episode.step_count.cpu().numpy().copy(),
        }

    def _info(self) -> dict[str, np.ndarray]:
        episode = self.env.episode
        info = {
            "similarity": episode.similarity.reshape(-1).cpu().numpy(),
            "category": episode.category.reshape(-1).cpu().numpy().copy(),
            "reference_id": episode.reference_index.cpu().numpy().copy(),
            "action_mask": self.env.action_mask().cpu().numpy().astype(np.int8),
        }
        return {**info, **{f"_{key}": np.ones(self.num_envs, dtype=bool) for key in info}}
