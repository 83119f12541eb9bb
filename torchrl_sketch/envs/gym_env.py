"""Gymnasium views of :class:`SketchEnv`: one pen as ``gymnasium.make("torchrl_sketch/Sketch-v0")``.

For tools that speak Gymnasium (Stable-Baselines3, CleanRL-style loops, env checkers, notebooks):
unpacked 0/1 uint8 images, the same dynamics and rewards as the batched TorchRL environment, which
does every step (:meth:`SketchEnv.advance`). The many-pen view is
:class:`torchrl_sketch.envs.vector_env.SketchVectorEnv` (``gymnasium.make_vec``).
"""

from __future__ import annotations

import operator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict, TensorDictBase

from torchrl_sketch import GYM_ID, canvas
from torchrl_sketch.data import (
    DEFAULT_TEST_FRACTION,
    DEFAULT_TRAIN_SIZE,
    DEFAULT_VAL_FRACTION,
    PAPER_CATEGORIES,
    build_references,
    paper_train_drawings,
)
from torchrl_sketch.envs.render import HumanWindow, sketch_frames
from torchrl_sketch.envs.sketch_env import EpisodeState, SketchEnv, Theta

__all__ = ["GYM_ID", "SketchGymEnv", "batched_env", "observation_space", "paper_references", "unpack_images"]


def paper_references(
    data_root: str | Path | None = None, train_size: int = DEFAULT_TRAIN_SIZE, test_fraction: float = DEFAULT_TEST_FRACTION,
    seed: int = 0, val_fraction: float = DEFAULT_VAL_FRACTION,
) -> TensorDict:
    """References of the paper's balanced training set (8 categories), indexed in the 13-category order.

    The defaults are those of ``conf/data/quickdraw.yaml`` (test and validation sketches held out).
    """
    drawings = paper_train_drawings(data_root, train_size=train_size, seed=seed, test_fraction=test_fraction,
                                    val_fraction=val_fraction)
    return build_references(drawings, PAPER_CATEGORIES)


def batched_env(
    num_envs: int,
    references: TensorDictBase | None = None,
    *,
    data_root: str | Path | None = None,
    train_size: int = DEFAULT_TRAIN_SIZE,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    val_fraction: float = DEFAULT_VAL_FRACTION,
    pixel_strokes: int | None = None,
    total_strokes: int = 150,
    similarity_scale: float = 1000.0,
    step_penalty: float = 0.02,
    slow_threshold: int = 5,
    theta: Theta | None = None,
    canvas_size: int = canvas.CANVAS_SIZE,
    device: torch.device | str | None = None,
) -> SketchEnv:
    """The :class:`SketchEnv` behind both Gymnasium views, from plain keyword arguments (no Hydra).

    Without ``references`` the paper's training set is read from ``data_root`` (default
    ``$QUICKDRAW_ROOT``). The episode settings default to ``conf/env/sketch.yaml`` and Table 2
    (``tests/test_gym_env.py`` checks they agree); without a classifier ``theta`` the pixel reward
    spans the whole episode (``pixel_strokes = total_strokes``), with one the paper's 100 pixel steps.
    """
    if references is None:
        references = paper_references(data_root, train_size, test_fraction, val_fraction=val_fraction)
    if pixel_strokes is None:
        pixel_strokes = total_strokes if theta is None else 100
    return SketchEnv(
        references,
        batch_size=num_envs,
        device=device,
        pixel_strokes=pixel_strokes,
        total_strokes=total_strokes,
        similarity_scale=similarity_scale,
        step_penalty=step_penalty,
        slow_threshold=slow_threshold,
        theta=theta,
        seed=0,
        canvas_size=canvas_size,
    )


def observation_space(canvas_size: int, total_strokes: int) -> spaces.Dict:
    """The observation space of one pen (see :class:`SketchGymEnv`)."""
    image = spaces.Box(0, 1, (canvas_size, canvas_size), dtype=np.uint8)
    return spaces.Dict(
        {
            "canvas": image,
            "reference": image,
            "pen": spaces.Box(0, canvas_size - 1, (2,), dtype=np.int64),
            "pen_down": spaces.Discrete(2),
            "step": spaces.Box(0, total_strokes, (1,), dtype=np.int64),
        }
    )


def unpack_images(packed: torch.Tensor, canvas_size: int) -> np.ndarray:
    """Packed canvases uint8 ``[n, P]`` (any device) -> fresh 0/1 uint8 NumPy images ``[n, M, M]``."""
    bits = np.unpackbits(packed.cpu().numpy(), axis=-1, bitorder="little")
    return bits[:, : canvas_size * canvas_size].reshape(-1, canvas_size, canvas_size)


def reset_options(options: dict[str, Any] | None, num_envs: int, device: torch.device) -> TensorDict | None:
    """The reset input of :class:`SketchEnv` for Gymnasium ``reset(options=...)``.

    The one option is ``"reference_index"``: the row of the references each environment redraws (an
    int, or one per environment), as for evaluation on a fixed list; otherwise references are drawn at random.
    """
    options = dict(options or {})
    chosen = options.pop("reference_index", None)
    if options:
        raise ValueError(f"reset options may only hold 'reference_index', got {sorted(options)}")
    if chosen is None:
        return None
    index = torch.as_tensor(np.asarray(chosen, dtype=np.int64), device=device).reshape(-1).expand(num_envs)
    return TensorDict({"reference_index": index.clone()}, batch_size=[num_envs], device=device)


class SketchGymEnv(gym.Env):
    """One sketching pen as a ``gymnasium.Env`` (``gymnasium.make("torchrl_sketch/Sketch-v0", **settings)``).

    **Observations:** ``"canvas"`` and ``"reference"`` uint8 ``[M, M]`` in {0, 1} (``image[y, x]``),
    ``"pen"`` int64 ``[2]`` ``(x, y)``, ``"pen_down"`` {0, 1} (whether the last move drew), ``"step"``
    int64 ``[1]``. **Actions:** ``Discrete(242)`` (:func:`torchrl_sketch.canvas.decode_action`).
    **Rewards** as :class:`SketchEnv`'s. ``info`` carries the blank-normalised ``"similarity"``, the
    reference's ``"category"``, ``"reference_id"`` (its row of the references) and ``"action_mask"``, int8
    ``[242]`` as Gymnasium's own envs give it (0 for the pen-up moves back to where the pen has stood
    since the canvas last changed: the revisit mask the shipped agent follows). The episode
    terminates after ``total_strokes`` steps (never truncates); step again only after ``reset()``.

    ``reset(seed=s)`` seeds the draw of references; ``options={"reference_index": i}`` picks one.
    ``render_mode="rgb_array"`` returns the picture of :func:`torchrl_sketch.envs.render.sketch_frames`
    (``render_scale`` screen pixels per canvas pixel); ``"human"`` shows it in a matplotlib window.
    Keyword ``settings`` are those of :func:`batched_env` (references or data root, episode settings).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 30}

    def __init__(
        self,
        references: TensorDictBase | None = None,
        render_mode: str | None = None,
        render_scale: int = 4,
        **settings: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if settings.get("device") not in (None, "cpu"):
            raise ValueError(f"one pen steps on the CPU (device={settings['device']!r}); SketchVectorEnv takes a device")
        self.env = batched_env(1, references, **settings)
        self.canvas_size = self.env.canvas_size
        self.render_mode, self.render_scale = render_mode, render_scale
        self.observation_space = observation_space(self.canvas_size, self.env.total_strokes)
        self.action_space = spaces.Discrete(SketchEnv.NUM_ACTIONS)
        self._actions = torch.arange(SketchEnv.NUM_ACTIONS).split(1)  # one [1] tensor per action, built once
        self._episode_over: bool | None = None  # None: not reset yet
        self._window = HumanWindow(GYM_ID, self.metadata["render_fps"]) if render_mode == "human" else None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(seed)
        self.env.reset(reset_options(options, 1, self.env.device))
        self._episode_over = False
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info()

    def step(self, action):
        if self._episode_over is None:
            raise RuntimeError("call reset() before step()")
        if self._episode_over:
            raise RuntimeError(f"the episode ended after {self.env.total_strokes} steps: call reset() before step()")
        reward, done = self.env.advance(self._actions[_action_index(action)])
        self._episode_over = bool(done.item())
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward.item(), self._episode_over, False, self._info()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() needs render_mode='rgb_array' or 'human' at construction, e.g. gymnasium.make(..., render_mode='rgb_array')")
            return None
        episode = self.env.episode
        size = self.canvas_size
        frame = sketch_frames(
            unpack_images(episode.canvas, size),
            unpack_images(episode.reference, size),
            episode.pen.numpy(),
            episode.pen_down.numpy()[:, 0],
            self.render_scale,
        )[0]
        if self.render_mode == "human":
            self._window.show(frame)
            return None
        return frame

    def close(self):
        if self._window is not None:
            self._window.close()

    def _observation(self) -> dict[str, Any]:
        episode, size = self.env.episode, self.canvas_size
        return {
            "canvas": np.unpackbits(episode.canvas.numpy()[0], bitorder="little")[: size * size].reshape(size, size),
            "reference": np.unpackbits(episode.reference.numpy()[0], bitorder="little")[: size * size].reshape(size, size),
            "pen": episode.pen.numpy()[0].copy(),
            "pen_down": int(episode.pen_down.item()),
            "step": episode.step_count.numpy()[0].copy(),
        }

    def _info(self) -> dict[str, Any]:
        episode: EpisodeState = self.env.episode
        return {
            "similarity": episode.similarity.item(),
            "category": episode.category.item(),
            "reference_id": episode.reference_index.item(),
            "action_mask": self.env.action_mask()[0].numpy().astype(np.int8),
        }


def _action_index(action) -> int:
    """An action as a Python int in ``[0, NUM_ACTIONS)``, or a clear error."""
    try:
        index = operator.index(action)
    except TypeError:
        raise ValueError(f"action must be an integer in [0, {SketchEnv.NUM_ACTIONS}), got {action!r}") from None
    if not 0 <= index < SketchEnv.NUM_ACTIONS:
        raise ValueError(f"action must be an integer in [0, {SketchEnv.NUM_ACTIONS}), got {index}")
    return index
