"""The batched sketch environment: ``B`` pens redrawing reference sketches on binary canvases."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_sketch import canvas

Theta = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]

REFERENCE_KEYS = ("reference", "start", "category")


class SketchEnv(EnvBase):
    """Redraw a reference sketch with patch-sized pen moves (Deep Robot Sketching, Sec. 4.1-4.2).

    **Task Description:** each of the ``B`` environments holds a pen over a blank binary
    ``canvas_size x canvas_size`` canvas and one reference sketch. Every step the agent picks one of
    :attr:`NUM_ACTIONS` actions: a move ``(dx, dy)`` inside the local patch, pen up or pen down.
    A pen-down move inks exactly the pixels ``cv2.line`` draws between the old and the new position
    (:func:`torchrl_sketch.canvas.stamp_table`), the same line model that rasterised the reference.

    **Randomizations:** at every (partial) reset each reset environment draws a reference uniformly
    from ``references`` with the environment's own ``torch.Generator`` (on its device), so
    :meth:`set_seed` makes episodes reproducible.

    **Success Conditions:** none; the episode ends (``terminated``) after ``total_strokes`` steps.
    ``similarity = 1 - sum((C-R)^2) / sum(R^2)`` reaches 1 for a pixel-perfect copy.

    **Goal Specification:** the reference canvas itself, observed at every step.

    **Observations** (per environment): ``"canvas"`` and ``"reference"`` uint8 ``[packed]`` bit-packed
    canvases (:func:`torchrl_sketch.canvas.pack_canvas`), ``"pen"`` int64 ``[2]`` ``(x, y)``,
    ``"pen_down"`` bool ``[1]`` (whether the last move drew), ``"step_count"`` int64 ``[1]`` (so the
    horizon is part of the state), ``"category"`` int64 ``[1]``, ``"similarity"`` float32 ``[1]``, plus
    every reference key named in ``carry_keys`` (e.g. ``"expert_actions"``, see
    :mod:`torchrl_sketch.training.expert`). :func:`torchrl_sketch.envs.observation.expand_observation`
    turns them into the paper's global and local streams.

    **Actions:** ``"action"`` int64 in ``[0, NUM_ACTIONS)``,
    ``pen_down * PATCH_SIZE**2 + (dy + MAX_STEP) * PATCH_SIZE + (dx + MAX_STEP)``
    (:func:`torchrl_sketch.canvas.decode_action`). The target is clamped to the canvas, and the move
    actually made (the clamped displacement) is the one drawn and judged.

    **Reward** (Eq. 4-6): at step ``k < pixel_strokes``, ``r = s_k - s_{k+1} - step_penalty * slow``
    with ``s = similarity_scale * sum((R-C)^2) / M^2`` and ``slow = |dx| < slow_threshold and
    |dy| < slow_threshold`` for the actual move; at ``pixel_strokes <= k < total_strokes``,
    ``r = theta(canvas after the step, category)``. The paper writes ``pixel_strokes >= total_strokes``
    while its Table 2 uses 100 and 150; we read it as ``pixel_strokes <= total_strokes``.

    Every step costs O(stroke length): the pixels of one move are gathered from the packed bytes, the
    squared-error count is updated only where new ink lands, and the new canvas is a fresh 882-byte
    copy per environment, so tensors already handed out are never modified.
    """

    NUM_ACTIONS = canvas.NUM_ACTIONS
    """Discrete actions: ``PATCH_SIZE**2`` moves, pen up or pen down."""
    PATCH_SIZE = canvas.PATCH_SIZE
    """Side of the local patch; moves reach ``MAX_STEP`` pixels per axis."""
    MAX_STEP = canvas.MAX_STEP
    """Largest displacement per axis of one move."""
    PEN_UP_STAY = int(canvas.encode_action(0, 0, 0))
    """The pen-up zero move: changes nothing but the step count."""

    batch_locked = True

    def __init__(
        self,
        references: TensorDictBase,
        batch_size: int | Sequence[int] = 1,
        device: torch.device | str | None = None,
        pixel_strokes: int = 100,
        total_strokes: int = 150,
        similarity_scale: float = 1000.0,
        step_penalty: float = 0.02,
        slow_threshold: int = 5,
        theta: Theta | None = None,
        seed: int | None = None,
        canvas_size: int = canvas.CANVAS_SIZE,
        carry_keys: Sequence[str] = (),
    ):
        num_envs = _num_envs(batch_size)
        device = torch.device("cpu" if device is None else device)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        if not 1 <= total_strokes:
            raise ValueError(f"total_strokes must be >= 1, got {total_strokes}")
        if not 0 <= pixel_strokes <= total_strokes:
            raise ValueError(
                f"pixel_strokes must lie in [0, total_strokes={total_strokes}] (the first pixel_strokes steps "
                f"are rewarded by similarity, the rest by the classifier), got {pixel_strokes}"
            )
        if theta is None and pixel_strokes < total_strokes:
            raise ValueError(
                f"steps {pixel_strokes}..{total_strokes - 1} are rewarded by the classifier, but theta is None: "
                f"pass theta=(canvas_packed [B, P], category [B]) -> [B], or set pixel_strokes=total_strokes"
            )
        self.canvas_size = canvas_size
        self.pixel_strokes = int(pixel_strokes)
        self.total_strokes = int(total_strokes)
        self.similarity_scale = float(similarity_scale)
        self.step_penalty = float(step_penalty)
        self.slow_threshold = int(slow_threshold)
        self.theta = theta
        self.carry_keys = tuple(carry_keys)
        self.references = _validated_references(references, canvas_size, self.carry_keys).to(device)
        self._reference_ink = _popcount(self.references["reference"]).to(torch.float32).clamp_min(1.0)
        self._build_tables()
        self._make_specs()
        self._generator = torch.Generator(device=device)
        self.set_seed(int(torch.empty((), dtype=torch.int64).random_()) if seed is None else seed)
        self._allocate_state()

    # ------------------------------------------------------------------------------------ setup
    def _build_tables(self) -> None:
        """Index tables of the hot path: displacement, flat pixel offsets and bit of every move."""
        size, patch, half = self.canvas_size, self.PATCH_SIZE, self.MAX_STEP
        offsets, valid = canvas.stamp_table(patch)
        moves = torch.arange(patch * patch)
        self._move_delta = torch.stack([moves % patch - half, moves // patch - half], 1).to(self.device)
        self._move_weights = torch.tensor([1, patch], device=self.device)
        self._move_centre = half * patch + half
        self._move_pixels = (offsets[..., 1] * size + offsets[..., 0]).to(self.device)
        self._move_valid = valid.to(self.device)
        self._bit_values = torch.tensor([1 << i for i in range(8)], dtype=torch.uint8, device=self.device)

    def _make_specs(self) -> None:
        batch, size = self.batch_size, self.canvas_size
        packed = canvas.packed_size(size)
        observation = {
            "canvas": Bounded(0, 255, (*batch, packed), dtype=torch.uint8, device=self.device),
            "reference": Bounded(0, 255, (*batch, packed), dtype=torch.uint8, device=self.device),
            "pen": Bounded(0, size - 1, (*batch, 2), dtype=torch.int64, device=self.device),
            "pen_down": Binary(1, (*batch, 1), dtype=torch.bool, device=self.device),
            "step_count": Bounded(0, self.total_strokes, (*batch, 1), dtype=torch.int64, device=self.device),
            "category": Unbounded((*batch, 1), dtype=torch.int64, device=self.device),
            "similarity": Unbounded((*batch, 1), dtype=torch.float32, device=self.device),
        }
        for key in self.carry_keys:
            value = self.references[key]
            observation[key] = Unbounded((*batch, *value.shape[1:]), dtype=value.dtype, device=self.device)
        self.observation_spec = Composite(observation, shape=batch, device=self.device)
        self.action_spec = Categorical(self.NUM_ACTIONS, batch, dtype=torch.int64, device=self.device)
        self.reward_spec = Unbounded((*batch, 1), dtype=torch.float32, device=self.device)
        self.done_spec = Composite(
            {key: Binary(1, (*batch, 1), dtype=torch.bool, device=self.device) for key in ("done", "terminated", "truncated")},
            shape=batch,
            device=self.device,
        )

    def _allocate_state(self) -> None:
        num_envs, device = self.batch_size[0], self.device
        packed = canvas.packed_size(self.canvas_size)
        self._reference_index = torch.zeros(num_envs, dtype=torch.int64, device=device)
        self._canvas = torch.zeros(num_envs, packed, dtype=torch.uint8, device=device)
        self._reference = torch.zeros(num_envs, packed, dtype=torch.uint8, device=device)
        self._pen = torch.zeros(num_envs, 2, dtype=torch.int64, device=device)
        self._pen_down = torch.zeros(num_envs, 1, dtype=torch.bool, device=device)
        self._step_count = torch.zeros(num_envs, 1, dtype=torch.int64, device=device)
        self._category = torch.zeros(num_envs, 1, dtype=torch.int64, device=device)
        self._error = torch.zeros(num_envs, dtype=torch.int64, device=device)
        self._ink = torch.ones(num_envs, dtype=torch.float32, device=device)
        self._carried = {key: self.references[key][self._reference_index] for key in self.carry_keys}

    def _set_seed(self, seed: int | None) -> None:
        self._generator.manual_seed(int(seed) if seed is not None else 0)

    # ------------------------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        """Start new episodes (pen up at the reference's start, blank canvas) where ``"_reset"`` is set."""
        num_envs = self.batch_size[0]
        drawn = torch.randint(
            len(self.references), (num_envs,), generator=self._generator, device=self.device
        )
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            mask = torch.ones(num_envs, dtype=torch.bool, device=self.device)
        else:
            mask = reset.reshape(num_envs).to(self.device)
        column = mask.unsqueeze(1)
        index = torch.where(mask, drawn, self._reference_index)
        self._reference_index = index
        references = self.references
        self._canvas = torch.where(column, 0, self._canvas).to(torch.uint8)
        self._reference = references["reference"][index]
        self._pen = torch.where(column, references["start"][index], self._pen)
        self._pen_down = self._pen_down & ~column
        self._step_count = torch.where(column, 0, self._step_count)
        self._category = references["category"][index].unsqueeze(1)
        self._ink = self._reference_ink[index]
        blank_error = self._ink.to(torch.int64)
        self._error = torch.where(mask, _popcount(self._reference), self._error)
        del blank_error
        self._carried = {key: references[key][index] for key in self.carry_keys}
        false = torch.zeros(num_envs, 1, dtype=torch.bool, device=self.device)
        return self._observation({"done": false, "terminated": false.clone(), "truncated": false.clone()})

    # ------------------------------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").reshape(-1)
        moves = self.PATCH_SIZE * self.PATCH_SIZE
        pen_down = action >= moves
        old = self._pen
        new = (old + self._move_delta[action % moves]).clamp_(0, self.canvas_size - 1)
        made = new - old
        made_move = (made * self._move_weights).sum(1) + self._move_centre
        drawn = self._move_valid[made_move] & pen_down.unsqueeze(1)
        pixels = (old[:, 1:] * self.canvas_size + old[:, :1]) + self._move_pixels[made_move]
        byte = pixels >> 3
        bit = self._bit_values[pixels & 7]
        fresh = ((self._canvas.gather(1, byte) & bit) == 0) & drawn
        on_reference = (self._reference.gather(1, byte) & bit) != 0
        fresh_count = fresh.sum(1)
        delta = fresh_count - 2 * (fresh & on_reference).sum(1)
        new_canvas = self._canvas.clone()
        new_canvas.scatter_add_(1, byte, bit * fresh)
        self._canvas = new_canvas
        self._error = self._error + delta
        self._pen = new
        self._pen_down = pen_down.unsqueeze(1)
        step = self._step_count
        self._step_count = step + 1
        reward = self._reward(step, delta, made)
        done = self._step_count >= self.total_strokes
        return self._observation(
            {"reward": reward, "done": done, "terminated": done.clone(), "truncated": torch.zeros_like(done)}
        )

    def _reward(self, step: torch.Tensor, delta: torch.Tensor, made: torch.Tensor) -> torch.Tensor:
        """Eq. 4-6: similarity gain minus the slow-move penalty, then the classifier's Theta."""
        slow = (made.abs() < self.slow_threshold).all(1, keepdim=True)
        pixel_scale = -self.similarity_scale / (self.canvas_size * self.canvas_size)
        reward = (delta.unsqueeze(1) * pixel_scale - slow * self.step_penalty).to(torch.float32)
        if self.pixel_strokes < self.total_strokes:
            classifier_phase = step >= self.pixel_strokes
            if bool(classifier_phase.any()):
                theta = self.theta(self._canvas, self._category.squeeze(1))
                theta = torch.as_tensor(theta, device=self.device).to(torch.float32).reshape(-1, 1)
                reward = torch.where(classifier_phase, theta, reward)
        return reward

    def _observation(self, extra: dict[str, torch.Tensor]) -> TensorDict:
        similarity = (1.0 - self._error / self._ink).unsqueeze(1)
        return TensorDict(
            {
                "canvas": self._canvas,
                "reference": self._reference,
                "pen": self._pen,
                "pen_down": self._pen_down,
                "step_count": self._step_count,
                "category": self._category,
                "similarity": similarity,
                **self._carried,
                **extra,
            },
            batch_size=self.batch_size,
            device=self.device,
        )


def _num_envs(batch_size: int | Sequence[int]) -> int:
    shape = [batch_size] if isinstance(batch_size, int) else list(batch_size)
    if len(shape) != 1 or int(shape[0]) < 1:
        raise ValueError(f"batch_size must be a positive int (number of environments), got {batch_size!r}")
    return int(shape[0])


def _popcount(packed: torch.Tensor) -> torch.Tensor:
    """Set bits per row of packed canvases ``[..., P]`` -> int64 ``[...]``."""
    shifts = torch.arange(8, dtype=torch.uint8, device=packed.device)
    return ((packed.unsqueeze(-1) >> shifts) & 1).sum((-2, -1))


def _validated_references(references: TensorDictBase, canvas_size: int, carry_keys: Sequence[str]) -> TensorDict:
    """Check the references TensorDict of :func:`torchrl_sketch.data.build_references`."""
    if not isinstance(references, TensorDictBase):
        raise TypeError(f"references must be a TensorDict (see torchrl_sketch.data.build_references), got {type(references)}")
    missing = [key for key in (*REFERENCE_KEYS, *carry_keys) if key not in references.keys()]
    if missing:
        raise KeyError(f"references lacks keys {missing}; it has {sorted(references.keys())}")
    if references.batch_dims != 1 or len(references) == 0:
        raise ValueError(f"references must have one non-empty batch dimension [K], got batch_size {references.batch_size}")
    packed = canvas.packed_size(canvas_size)
    reference, start, category = (references[key] for key in REFERENCE_KEYS)
    if reference.dtype != torch.uint8 or reference.shape[1:] != (packed,):
        raise ValueError(
            f"references['reference'] must be uint8 [K, {packed}] (packed {canvas_size}x{canvas_size} canvases), "
            f"got {reference.dtype} {list(reference.shape)}"
        )
    if start.shape[1:] != (2,) or start.is_floating_point():
        raise ValueError(f"references['start'] must be integer [K, 2] (x, y), got {start.dtype} {list(start.shape)}")
    outside = ((start < 0) | (start >= canvas_size)).any(1).nonzero()
    if len(outside):
        row = int(outside[0])
        raise ValueError(f"references['start'][{row}] = {start[row].tolist()} lies outside the {canvas_size}-pixel canvas")
    if category.shape[1:] != () or category.is_floating_point():
        raise ValueError(f"references['category'] must be integer [K], got {category.dtype} {list(category.shape)}")
    selected = {key: references[key] for key in (*REFERENCE_KEYS, *carry_keys)}
    selected["start"] = start.to(torch.int64)
    selected["category"] = category.to(torch.int64)
    return TensorDict(selected, batch_size=references.batch_size[:1])
