"""The paper's two network inputs, built on demand from the environment's compact observation.

The environment stores bit-packed canvases and the pen position only (a few hundred bytes per
environment, cheap to step and to keep in a replay buffer); the Q-network calls
:func:`expand_observation` to get the global stream (generated canvas, reference, distance map of
Eq. 3, colour map) and the local stream (the patch of the generated canvas around the pen), plus the
optional channels and time features of ``conf/model`` (options beyond the paper).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_sketch import canvas


def expand_observation(
    td: TensorDictBase,
    canvas_size: int = canvas.CANVAS_SIZE,
    patch_size: int = canvas.PATCH_SIZE,
    local_reference: bool = False,
    remaining_ink: bool = False,
    coordinates: bool = False,
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Global ``[..., C, M, M]`` and local ``[..., c, N, N]`` streams of Sec. 4.1, in ``dtype``.

    Reads ``"canvas"``, ``"reference"`` (packed uint8 ``[..., P]``), ``"pen"`` (int64 ``[..., 2]``,
    ``(x, y)``) and ``"pen_down"`` (bool ``[..., 1]``) with any leading batch dimensions. The local
    patch is centred on the pen and pads outside the canvas with background (0).

    The paper's streams: global = (generated canvas, reference, distance map of Eq. 3, colour map),
    local = the generated canvas' patch. Options beyond the paper, each adding channels in this order:

    * ``local_reference``: the reference's patch in the local stream, so the agent sees at pixel
      resolution where the ink it should follow lies around the pen;
    * ``remaining_ink``: the reference ink not yet drawn (reference AND NOT canvas), in both streams:
      what is left to do, without the network having to subtract two images;
    * ``coordinates``: ``x / M`` and ``y / M`` planes in the global stream (CoordConv), absolute
      positions for the stride-4 convolutions.

    The global stream comes out channels-last in memory (a ``[..., C, M, M]`` view of ``[..., M, M, C]``
    data), the layout the convolutions run fastest in, so no copy is needed before the network.
    Every plane but the distance map is exactly 0/1, so ``dtype=torch.bfloat16`` (the network's
    autocast type) loses nothing there and halves the memory traffic.
    """
    generated = canvas.unpack_canvas(td.get("canvas"), canvas_size, dtype)
    reference = canvas.unpack_canvas(td.get("reference"), canvas_size, dtype)
    pen = td.get("pen")
    pen_down = td.get("pen_down").to(dtype)
    global_planes = [generated, reference, distance_map(pen, canvas_size).to(dtype), pen_down.unsqueeze(-1).expand_as(generated)]
    local_images = [generated, reference] if local_reference else [generated]
    if remaining_ink:
        remaining = reference * (1.0 - generated)
        global_planes.append(remaining)
        local_images.append(remaining)
    if coordinates:
        grid = torch.arange(canvas_size, device=pen.device, dtype=torch.float32).div(canvas_size).to(dtype)
        global_planes.append(grid.expand_as(generated))
        global_planes.append(grid.unsqueeze(-1).expand_as(generated))
    return (
        torch.stack(global_planes, dim=-1).movedim(-1, -3),
        torch.stack([local_patch(image, pen, patch_size) for image in local_images], dim=-3),
    )


def stream_channels(local_reference: bool = False, remaining_ink: bool = False, coordinates: bool = False) -> tuple[int, int]:
    """Channels of the global and local streams :func:`expand_observation` builds with these options."""
    return 4 + remaining_ink + 2 * coordinates, 1 + local_reference + remaining_ink


def time_features(step_count: torch.Tensor, total_strokes: int, pixel_strokes: int) -> torch.Tensor:
    """``[..., 2]``: the share of the episode left, ``(T - k) / T``, and the phase (1 once ``k >= pixel_strokes``).

    Episodes end after ``T = total_strokes`` steps and switch from the pixel reward to Theta at
    ``pixel_strokes``: with these two numbers the value of a state is a function of the observation.
    """
    step = step_count.to(torch.float32)
    return torch.cat([(total_strokes - step) / total_strokes, (step >= pixel_strokes).to(torch.float32)], dim=-1)


def distance_map(pen: torch.Tensor, canvas_size: int = canvas.CANVAS_SIZE) -> torch.Tensor:
    """Eq. 3: ``D(x, y) = sqrt((x - px)^2 + (y - py)^2) / M`` for pens ``[..., 2]`` -> ``[..., M, M]``."""
    grid = torch.arange(canvas_size, device=pen.device, dtype=torch.float32)
    px = pen[..., 0:1].to(torch.float32)
    py = pen[..., 1:2].to(torch.float32)
    dx2 = (grid - px).square().unsqueeze(-2)
    dy2 = (grid - py).square().unsqueeze(-1)
    return (dx2 + dy2).sqrt() / canvas_size


def local_patch(image: torch.Tensor, pen: torch.Tensor, patch_size: int = canvas.PATCH_SIZE) -> torch.Tensor:
    """The ``N x N`` window of ``image [..., M, M]`` centred on ``pen [..., 2]``; zeros outside."""
    size = image.shape[-1]
    half = patch_size // 2
    window = torch.arange(-half, half + 1, device=pen.device)
    cols = pen[..., 0:1] + window
    rows = pen[..., 1:2] + window
    inside = ((rows >= 0) & (rows < size)).unsqueeze(-1) & ((cols >= 0) & (cols < size)).unsqueeze(-2)
    flat_index = rows.clamp(0, size - 1).unsqueeze(-1) * size + cols.clamp(0, size - 1).unsqueeze(-2)
    flat_image = image.reshape(*image.shape[:-2], size * size)
    patch = flat_image.gather(-1, flat_index.reshape(*flat_index.shape[:-2], -1))
    patch = patch.reshape(*flat_index.shape)
    return patch * inside


def translated_at_random(td: TensorDictBase, max_shift: int, generator: torch.Generator,
                         canvas_size: int = canvas.CANVAS_SIZE) -> TensorDictBase:
    """The same states, each moved by its own random whole-pixel shift of at most ``max_shift`` each way.

    Random-shift augmentation (DrQ, Kostrikov et al. 2021) made exact for this environment: moving the
    canvas, the reference and the pen together gives the state of the same sketch drawn that much
    further over, whose correct moves, rewards and local patch are the same (the actions are relative
    to the pen). A transition's next state (``"next"``, where ``td`` has one) moves with it, so a replayed
    transition stays a transition of the moved sketch. Each sample's shift is drawn uniformly from the
    range that keeps its ink, in both states, and its pen on the canvas (:func:`shift_range`), so
    nothing is cut off at an edge. The stride-4 global convolutions see a one-pixel move as a different
    image; trained on moved copies, the network cannot tie its choices to where on that stride the
    sketch happens to lie.
    """
    shifts = []
    for low, high in shift_range(td, max_shift, canvas_size):
        draw = torch.rand(len(low), generator=generator).to(low.device)
        shifts.append(low + (draw * (high - low + 1)).long().minimum(high - low))
    return translated(td, *shifts, canvas_size)


def shift_range(td: TensorDictBase, max_shift: int, canvas_size: int = canvas.CANVAS_SIZE
                ) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Per axis (x, then y), the lowest and highest shifts ``[B]`` within ``max_shift`` that keep each
    state's ink (canvas and reference, and its next state's where ``td`` has one) and pen on the canvas."""
    prefixes = _state_prefixes(td)
    ink = torch.stack([canvas.unpack_canvas(td.get((*prefix, key)), canvas_size) for prefix in prefixes
                       for key in ("canvas", "reference")]).amax(0).bool()  # [B, M, M]
    pens = torch.stack([td.get((*prefix, "pen")) for prefix in prefixes])  # [P, B, 2] as (x, y)
    index = torch.arange(canvas_size, device=ink.device)
    ranges = []
    for axis, occupied in ((0, ink.any(1)), (1, ink.any(2))):  # x: the occupied columns, y: the rows
        first = torch.where(occupied, index, canvas_size).amin(1).minimum(pens[..., axis].amin(0))
        last = torch.where(occupied, index, -1).amax(1).maximum(pens[..., axis].amax(0))
        ranges.append(((-first).clamp(min=-max_shift), (canvas_size - 1 - last).clamp(max=max_shift)))
    return ranges


def translated(td: TensorDictBase, dx: torch.Tensor, dy: torch.Tensor, canvas_size: int = canvas.CANVAS_SIZE
               ) -> TensorDictBase:
    """``td`` with state ``b`` (and its next state, where there is one) moved ``dx[b]`` pixels right and
    ``dy[b]`` down: canvas, reference and pen; ink moved past an edge is cut (:func:`shift_range` says
    which shifts keep it)."""
    moved = td.clone(False)
    for prefix in _state_prefixes(td):
        for key in ("canvas", "reference"):
            image = canvas.unpack_canvas(td.get((*prefix, key)), canvas_size)
            moved.set((*prefix, key), canvas.pack_canvas(canvas.shift_images(image, dx, dy)))
        moved.set((*prefix, "pen"), td.get((*prefix, "pen")) + torch.stack([dx, dy], dim=-1))
    return moved


def _state_prefixes(td: TensorDictBase) -> list[tuple[str, ...]]:
    """Where ``td`` keeps its states: the top level, and ``"next"`` for a transition."""
    return [()] + ([("next",)] if "next" in td else [])
