"""The batched sketch environment: ``B`` pens redrawing reference sketches on binary canvases."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_sketch import canvas

Theta = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
Restarts = Callable[[torch.Tensor], "tuple[torch.Tensor, TensorDictBase] | None"]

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
    :meth:`set_seed` makes episodes reproducible. A reset tensordict carrying
    ``"reference_index"`` int64 ``[B]`` picks the references instead (evaluation on a fixed list).
    Otherwise, with :attr:`restarts` set, some reset environments start from a stored mid-episode
    state instead (:meth:`restore`; Double-DQN's ``dqn.restart``).

    **Success Conditions:** none; the episode ends (``terminated``) after ``total_strokes`` steps.
    ``similarity = 1 - sum((C-R)^2) / sum(R^2)`` reaches 1 for a pixel-perfect copy.

    **Goal Specification:** the reference canvas itself, observed at every step.

    **Observations** (per environment): ``"canvas"`` and ``"reference"`` uint8 ``[packed]`` bit-packed
    canvases (:func:`torchrl_sketch.canvas.pack_canvas`), ``"pen"`` int64 ``[2]`` ``(x, y)``,
    ``"pen_down"`` bool ``[1]`` (whether the last move drew), ``"step_count"`` int64 ``[1]`` (so the
    horizon is part of the state), ``"category"`` int64 ``[1]``, ``"reference_id"`` int64 ``[1]`` (the
    row of ``references`` being drawn, for policies that know the references, such as the expert; a
    different key from the reset input ``"reference_index"``, so partial resets still draw anew),
    ``"similarity"`` float32 ``[1]``, ``"action_mask"`` bool ``[NUM_ACTIONS]`` (False for a pen-up move
    to a position the pen has stood on since the canvas last changed: a pen-up move changes nothing, so
    a policy that makes one goes round in a cycle; every pen-down move stays True; see
    :attr:`visited`), plus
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

    Every step costs O(stroke length) besides one copy of the packed canvas: the pixels of one move
    are looked up in tables built once (:meth:`_build_tables`) and gathered from the packed bytes, the
    squared-error count is updated only where new ink lands, the new canvas is a fresh copy
    (``M * M / 8`` bytes per environment), so tensors already handed out are never modified, and the
    revisit mask gathers 121 bytes of the positions visited (:attr:`visited`).
    :meth:`advance` is the same step without TensorDicts, for the Gymnasium views.
    """

    NUM_ACTIONS = canvas.NUM_ACTIONS
    """Discrete actions: ``PATCH_SIZE**2`` moves, pen up or pen down."""
    PATCH_SIZE = canvas.PATCH_SIZE
    """Side of the local patch; moves reach ``MAX_STEP`` pixels per axis."""
    MAX_STEP = canvas.MAX_STEP
    """Largest displacement per axis of one move."""
    PEN_UP_STAY = int(canvas.encode_action(0, 0, 0))
    """The pen-up zero move: changes nothing but the step count."""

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
        if total_strokes < 1:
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
        self._reference_bits = _popcount(self.references["reference"])
        self._reference_ink = self._reference_bits.to(torch.float32).clamp_min(1.0)
        self._build_tables()
        self._make_specs()
        self._generator = torch.Generator(device=device)
        self.set_seed(int(torch.empty((), dtype=torch.int64).random_()) if seed is None else seed)
        self._allocate_state()
        self.restarts: Restarts | None = None
        """Called at every reset with the reset mask ``[B]``: None, or ``(where [B] bool, states)`` to :meth:`restore`."""

    @property
    def visited(self) -> torch.Tensor:
        """bool ``[B, M * M]``: the positions (``y * M + x``) the pen has stood on since the canvas last changed.

        Reset to the start position at every reset and to the pen's position whenever a move inks a new
        pixel. ``"action_mask"`` is False for the pen-up moves that land on one of them. A greedy policy
        that follows the mask cannot fall into a pen-up cycle: every pen-up move reaches a new position.
        Kept bit-packed like the canvas (``M * M / 8`` bytes per environment), so the mask reads it
        with the same byte gathers as a move's pixels.
        """
        return canvas.unpack_canvas(self._state.visited, self.canvas_size).reshape(len(self._state.visited), -1).bool()

    # ------------------------------------------------------------------------------------ setup
    def _build_tables(self) -> None:
        """Lookup tables of the hot path, so a step is a short, fixed chain of gathers on ``[B, K]`` tensors.

        Pixels are addressed on a padded grid of side ``W = M + 2 * margin`` whose margin holds every pixel
        a stroke can reach from a pen on the canvas: the pixel ``(x, y)`` is the cell
        ``(y + margin) * W + (x + margin)``. A stroke from the pen ``(px, py)`` covers the cells
        ``py * W + px + stroke_cells[action]``; each cell maps to a byte of the packed canvas and the bit
        of that byte (bit 0, no pixel, off the canvas). Pen-up actions and the unused table entries of
        short strokes point into a region of bit-0 cells past the grid, so they ink nothing.
        """
        size, patch = self.canvas_size, self.PATCH_SIZE
        offsets, valid = canvas.stamp_table(patch)
        margin = int(offsets.abs().max())
        width = size + 2 * margin
        nowhere = width * width  # first cell past the grid; nowhere + any pen cell (< size * width) is in the table
        moves = torch.arange(patch * patch)
        delta = torch.stack([moves % patch - self.MAX_STEP, moves // patch - self.MAX_STEP], 1)
        stroke_cells = (offsets[..., 1] + margin) * width + offsets[..., 0] + margin
        stroke_cells = torch.where(valid, stroke_cells, nowhere)
        self._action_delta = torch.cat([delta, delta]).to(self.device)
        self._action_weights = torch.tensor([1, patch], device=self.device)
        self._pen_weights = torch.tensor([1, width], device=self.device)
        self._stroke_cells = torch.cat([torch.full_like(stroke_cells, nowhere), stroke_cells]).to(self.device)
        ys, xs = torch.meshgrid(torch.arange(width) - margin, torch.arange(width) - margin, indexing="ij")
        on_canvas = ((xs >= 0) & (xs < size) & (ys >= 0) & (ys < size)).reshape(-1)
        pixel = (ys * size + xs).reshape(-1)
        cell_byte = torch.zeros(width * (width + size), dtype=torch.int64)
        cell_bit = torch.zeros(width * (width + size), dtype=torch.uint8)
        cell_byte[: width * width] = torch.where(on_canvas, pixel >> 3, 0)
        cell_bit[: width * width] = torch.where(on_canvas, 1 << (pixel & 7), 0).to(torch.uint8)
        self._cell_byte, self._cell_bit = cell_byte.to(self.device), cell_bit.to(self.device)
        slow = (delta.abs() < self.slow_threshold).all(1)
        self._slow_penalty = (torch.cat([slow, slow]) * torch.tensor(self.step_penalty, dtype=torch.float32)).to(self.device)
        self._pixel_reward_scale = -self.similarity_scale / (size * size)
        # The cell each pen-up move lands on, from every cell: [M * M, PATCH_SIZE**2] (revisit mask).
        cells = torch.arange(size * size)
        landing = (torch.stack([cells % size, cells // size], 1).unsqueeze(1) + delta).clamp(0, size - 1)
        landing = landing[..., 1] * size + landing[..., 0]
        self._landing_byte = (landing >> 3).to(self.device)
        self._landing_bit = (1 << (landing & 7)).to(torch.uint8).to(self.device)
        self._pen_down_allowed = torch.ones(1, patch * patch, dtype=torch.bool, device=self.device)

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
            "reference_id": Bounded(0, len(self.references) - 1, (*batch, 1), dtype=torch.int64, device=self.device),
            "similarity": Unbounded((*batch, 1), dtype=torch.float32, device=self.device),
            "action_mask": Binary(self.NUM_ACTIONS, (*batch, self.NUM_ACTIONS), dtype=torch.bool, device=self.device),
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
        self._state = EpisodeState()
        state = self._state
        state.reference_index = torch.zeros(num_envs, dtype=torch.int64, device=device)
        state.canvas = torch.zeros(num_envs, packed, dtype=torch.uint8, device=device)
        state.reference = torch.zeros(num_envs, packed, dtype=torch.uint8, device=device)
        state.pen = torch.zeros(num_envs, 2, dtype=torch.int64, device=device)
        state.pen_down = torch.zeros(num_envs, 1, dtype=torch.bool, device=device)
        state.step_count = torch.zeros(num_envs, 1, dtype=torch.int64, device=device)
        state.category = torch.zeros(num_envs, 1, dtype=torch.int64, device=device)
        state.error = torch.zeros(num_envs, 1, dtype=torch.int64, device=device)
        state.ink = torch.ones(num_envs, 1, dtype=torch.float32, device=device)
        state.visited = torch.zeros(num_envs, packed, dtype=torch.uint8, device=device)
        state.carried = {key: self.references[key][state.reference_index] for key in self.carry_keys}

    def _set_seed(self, seed: int | None) -> None:
        self._generator.manual_seed(int(seed) if seed is not None else 0)

    @property
    def episode(self) -> EpisodeState:
        """The current episode tensors (read them; :meth:`reset` and :meth:`advance` replace them)."""
        return self._state

    @property
    def reference_index(self) -> torch.Tensor:
        """Row of ``references`` each environment is drawing, int64 ``[B]``."""
        return self._state.reference_index

    # ------------------------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        """Start new episodes (pen up at the reference's start, blank canvas) where ``"_reset"`` is set."""
        num_envs, state, references = self.batch_size[0], self._state, self.references
        chosen = None if tensordict is None else tensordict.get("reference_index", None)
        if chosen is None:
            drawn = torch.randint(len(references), (num_envs,), generator=self._generator, device=self.device)
        else:
            drawn = chosen.reshape(num_envs).to(self.device, torch.int64)
            if int(drawn.min()) < 0 or int(drawn.max()) >= len(references):
                raise IndexError(
                    f"reference_index values must lie in [0, {len(references)}), "
                    f"got [{int(drawn.min())}, {int(drawn.max())}]"
                )
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            mask = torch.ones(num_envs, dtype=torch.bool, device=self.device)
        else:
            mask = reset.reshape(num_envs).to(self.device)
        column = mask.unsqueeze(1)
        index = torch.where(mask, drawn, state.reference_index)
        self._follow_references(index)
        state.canvas = torch.where(column, 0, state.canvas)
        state.pen = torch.where(column, references["start"][index], state.pen)
        state.pen_down = state.pen_down & ~column
        state.step_count = torch.where(column, 0, state.step_count)
        state.error = torch.where(column, self._reference_bits[index].unsqueeze(1), state.error)
        state.visited = self._with_pen(state.visited.mul_(~column), state.pen)
        restart = self.restarts(mask) if self.restarts is not None and chosen is None else None
        if restart is not None:
            where, states = restart
            if bool((where.to(self.device) & ~mask).any()):
                raise ValueError("restarts may only restore environments that are being reset, but got "
                                 f"{where.nonzero().flatten().tolist()} for resets {mask.nonzero().flatten().tolist()}")
            self.restore(where, states)
        false = torch.zeros(num_envs, 1, dtype=torch.bool, device=self.device)
        return self._observation({"done": false, "terminated": false.clone(), "truncated": false.clone()})

    def restore(self, where: torch.Tensor, states: TensorDictBase) -> None:
        """Put the environments ``where`` (bool ``[B]``) into ``states``, one row per True, in order.

        ``states`` holds observations of this env's kind (``"reference_id"``, ``"canvas"``, ``"pen"``,
        ``"pen_down"``, ``"step_count"``) taken right after a move that inked a new pixel: the revisit
        mask then holds the pen's position alone, so the restored state is the one observed, exactly.
        The squared error, the ink and the carried keys follow from the reference and the canvas.
        """
        state, references = self._state, self.references
        where = where.to(self.device)
        rows = where.nonzero().squeeze(1)
        states = states.to(self.device)
        if len(states) != len(rows):
            raise ValueError(f"restore got {len(states)} states for {len(rows)} environments")
        if len(rows):
            for key, high in (("step_count", self.total_strokes), ("reference_id", len(references)),
                              ("pen", self.canvas_size)):
                value = states[key]
                if int(value.min()) < 0 or int(value.max()) >= high:
                    raise ValueError(f"restored {key} values must lie in [0, {high}), got "
                                     f"[{int(value.min())}, {int(value.max())}]")
        chosen = states["reference_id"].reshape(-1).to(torch.int64)
        self._follow_references(state.reference_index.index_copy(0, rows, chosen))
        state.canvas = state.canvas.index_copy(0, rows, states["canvas"])
        state.pen = state.pen.index_copy(0, rows, states["pen"])
        state.pen_down = state.pen_down.index_copy(0, rows, states["pen_down"])
        state.step_count = state.step_count.index_copy(0, rows, states["step_count"])
        state.error = _popcount(state.canvas ^ state.reference).unsqueeze(1)
        state.visited = self._with_pen(state.visited.mul_(~where.unsqueeze(1)), state.pen)

    def copy_episodes(self, source: SketchEnv, repeats: int) -> None:
        """Put every environment into the state of one of ``source``'s, each of those ``repeats`` times in a row
        (``self.batch_size == repeats * source.batch_size``, the same references): the branches of a lookahead
        (:mod:`torchrl_sketch.training.lookahead`). Exact, revisit mask included, from any state."""
        if self.batch_size[0] != repeats * source.batch_size[0] or len(self.references) != len(source.references):
            raise ValueError(f"copy_episodes needs {repeats} x {source.batch_size[0]} environments over the same "
                             f"{len(source.references)} references, got {self.batch_size[0]} over {len(self.references)}")
        state, origin = self._state, source.episode
        for name in EpisodeState.TENSORS:
            setattr(state, name, getattr(origin, name).repeat_interleave(repeats, 0).to(self.device))
        state.carried = {key: value.repeat_interleave(repeats, 0).to(self.device) for key, value in origin.carried.items()}

    def movable(self, dx: int, dy: int) -> torch.Tensor:
        """bool ``[B]``: the environments whose state :meth:`copy_moved` can move ``dx`` right and ``dy``
        down (pen, ink and visited positions all stay on the canvas)."""
        state, size = self._state, self.canvas_size
        pen = state.pen + torch.tensor([dx, dy], device=self.device)
        return (((pen >= 0) & (pen < size)).all(1) & canvas.keeps_ink(state.canvas, dx, dy, size)
                & canvas.keeps_ink(state.visited, dx, dy, size))

    def copy_moved(self, source: SketchEnv, dx: int, dy: int, rows: torch.Tensor | None = None) -> None:
        """Put environment ``i`` into the state of ``source``'s environment ``rows[i]`` (all of them by
        default) moved ``dx`` pixels right and ``dy`` down (canvas, pen, visited positions), over this env's
        reference ``i``, which must be that environment's reference moved as much
        (:func:`~torchrl_sketch.data.translate_references`). The step, the pen's state and the squared error
        carry over: a move that keeps all the ink on the canvas keeps the error too. Refuses, naming them,
        environments that :meth:`movable` says cannot be moved."""
        rows = torch.arange(source.batch_size[0]) if rows is None else rows.cpu()
        if self.batch_size[0] != len(rows) or len(self.references) != len(rows):
            raise ValueError(f"copy_moved needs {len(rows)} environments over {len(rows)} references (one per "
                             f"row of the source), got {self.batch_size[0]} over {len(self.references)}")
        state, origin, size = self._state, source.episode, self.canvas_size
        stuck = rows[~source.movable(dx, dy).cpu()[rows]].tolist()
        if stuck:
            raise ValueError(f"moving by ({dx}, {dy}) pixels takes the pen, ink or visited positions of the source's "
                             f"environments {stuck[:10]} off the {size}x{size} canvas; expected those that "
                             "movable() allows")
        take = {name: getattr(origin, name).index_select(0, rows.to(origin.pen.device))
                for name in ("pen", "canvas", "visited", "pen_down", "step_count", "error")}
        self._follow_references(torch.arange(len(rows), device=self.device))
        state.canvas = canvas.translate_packed(take["canvas"], dx, dy, size).to(self.device)
        state.visited = canvas.translate_packed(take["visited"], dx, dy, size).to(self.device)
        state.pen = (take["pen"] + torch.tensor([dx, dy], device=origin.pen.device)).to(self.device)
        for name in ("pen_down", "step_count", "error"):
            setattr(state, name, take[name].to(self.device))

    def observe(self) -> TensorDict:
        """The observation of the current state, as :meth:`reset` and :meth:`step` return it (without done keys)."""
        return self._observation({})

    def _follow_references(self, index: torch.Tensor) -> None:
        """Point every environment at its row ``index`` (int64 ``[B]``) of ``references``: the reference
        canvas, category, ink and carried keys that a reset or a restore then holds."""
        state, references = self._state, self.references
        state.reference_index = index
        state.reference = references["reference"][index]
        state.category = references["category"][index].unsqueeze(1)
        state.ink = self._reference_ink[index].unsqueeze(1)
        state.carried = {key: references[key][index] for key in self.carry_keys}

    # ------------------------------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        reward, done = self.advance(tensordict.get("action"))
        return self._observation(
            {"reward": reward, "done": done, "terminated": done.clone(), "truncated": torch.zeros_like(done)}
        )

    def advance(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Apply one action per environment: the dynamics behind :meth:`step`, without TensorDicts.

        ``action`` int64 ``[B]`` (or ``[B, 1]``). Returns ``reward`` float32 ``[B, 1]`` and ``done`` bool
        ``[B, 1]``; the new observation is :attr:`episode`. The Gymnasium views call this directly: at
        one or a few environments a step costs a few dozen small tensor operations, and TorchRL's
        generic step checks would cost as much again.
        """
        state = self._state
        action = action.reshape(-1)
        target = state.pen + self._action_delta.index_select(0, action)
        new = target.clamp(0, self.canvas_size - 1)
        made_action = action + ((new - target) * self._action_weights).sum(1)  # the clamped move, same pen state
        pen_cell = (state.pen * self._pen_weights).sum(1, keepdim=True)
        cells = pen_cell + self._stroke_cells.index_select(0, made_action)
        byte, bit = self._cell_byte.take(cells), self._cell_bit.take(cells)
        new_ink = bit & ~state.canvas.gather(1, byte)
        new_on_reference = new_ink & state.reference.gather(1, byte)
        delta = torch.sub(new_ink.count_nonzero(1), new_on_reference.count_nonzero(1), alpha=2)
        state.canvas = state.canvas.scatter_add(1, byte, new_ink)
        state.error = state.error + delta.unsqueeze(1)
        state.visited = self._with_pen(state.visited.mul_((new_ink == 0).all(1, keepdim=True)), new)
        state.pen = new
        state.pen_down = (made_action >= self.NUM_ACTIONS // 2).unsqueeze(1)
        step = state.step_count
        state.step_count = step + 1
        reward = self._reward(step, delta, made_action)
        return reward, state.step_count >= self.total_strokes

    def _reward(self, step: torch.Tensor, delta: torch.Tensor, made_action: torch.Tensor) -> torch.Tensor:
        """Eq. 4-6: similarity gain minus the slow-move penalty, then the classifier's Theta."""
        reward = (delta * self._pixel_reward_scale - self._slow_penalty.index_select(0, made_action)).unsqueeze(1)
        if self.pixel_strokes < self.total_strokes:
            classifier_phase = step >= self.pixel_strokes
            if bool(classifier_phase.any()):
                with torch.no_grad():
                    theta = self.theta(self._state.canvas, self._state.category.squeeze(1))
                theta = torch.as_tensor(theta, device=self.device).to(torch.float32)
                if theta.numel() != self.batch_size[0]:
                    raise ValueError(f"theta must return one value per environment [{self.batch_size[0]}], got {list(theta.shape)}")
                theta = theta.reshape(-1, 1)
                reward = torch.where(classifier_phase, theta, reward)
        return reward.to(torch.float32)

    def _with_pen(self, visited: torch.Tensor, pen: torch.Tensor) -> torch.Tensor:
        """``visited`` (packed, ``[B, P]``) with the pen positions ``[B, 2]`` set, written in place."""
        cell = pen[:, 1:] * self.canvas_size + pen[:, :1]
        byte = cell >> 3
        return visited.scatter_(1, byte, visited.gather(1, byte) | (1 << (cell & 7)).to(torch.uint8))

    def action_mask(self) -> torch.Tensor:
        """The ``"action_mask"`` observation of the current state, bool ``[B, NUM_ACTIONS]`` (:attr:`visited`)."""
        state = self._state
        cell = state.pen[:, 1] * self.canvas_size + state.pen[:, 0]
        byte, bit = self._landing_byte.index_select(0, cell), self._landing_bit.index_select(0, cell)
        revisits = (state.visited.gather(1, byte) & bit) != 0
        return torch.cat([~revisits, self._pen_down_allowed.expand(len(revisits), -1)], dim=1)

    def _observation(self, extra: dict[str, torch.Tensor]) -> TensorDict:
        """The output TensorDict; its tensors are fresh or never modified again, so safe to keep."""
        state = self._state
        source = {
            "canvas": state.canvas,
            "reference": state.reference,
            "pen": state.pen,
            "pen_down": state.pen_down,
            "step_count": state.step_count,
            "category": state.category,
            "reference_id": state.reference_index.unsqueeze(1),
            "similarity": state.similarity,
            "action_mask": self.action_mask(),
            **state.carried,
            **extra,
        }
        # Every tensor is already on the env's device with batch shape [B]: skip the per-key checks.
        return TensorDict._new_unsafe(source, batch_size=self.batch_size, device=self.device)


class EpisodeState:
    """The batched episode tensors, as the last :meth:`SketchEnv.reset` or :meth:`SketchEnv.advance` left them.

    A plain object, so updates skip ``nn.Module.__setattr__``. Every update replaces a tensor rather than
    writing into it, so a tensor read from here is never modified afterwards, except ``visited``
    (uint8 ``[B, M * M / 8]``, the positions of :attr:`SketchEnv.visited`, bit-packed like the canvas),
    which is cleared and gets the pen's new position in place and is never handed out. Shapes as in the observations
    of :class:`SketchEnv`; ``error`` int64 ``[B, 1]`` is ``sum((C-R)^2)`` and ``ink`` float32 ``[B, 1]``
    is ``sum(R^2)`` (at least 1).
    """

    TENSORS = ("canvas", "category", "error", "ink", "pen", "pen_down", "reference", "reference_index", "step_count",
               "visited")
    """The attributes that are one tensor each; ``carried`` is a dict of them, by key."""
    __slots__ = (*TENSORS, "carried")

    @property
    def similarity(self) -> torch.Tensor:
        """``1 - sum((C-R)^2) / sum(R^2)``, float32 ``[B, 1]``."""
        return torch.rsub(self.error / self.ink, 1.0)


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
