"""The paper's two network inputs, built on demand from the environment's compact observation.

The environment stores bit-packed canvases and the pen position only (a few hundred bytes per
environment, cheap to step and to keep in a replay buffer); the Q-network calls
:func:`expand_observation` to get the global stream (generated canvas, reference, distance map of
Eq. 3, colour map) and the local stream (the patch of the generated canvas around the pen; with
``local_reference`` also the reference's patch, an option beyond the paper).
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
) -> tuple[torch.Tensor, torch.Tensor]:
    """Global ``[..., 4, M, M]`` and local ``[..., C, N, N]`` float32 streams of Sec. 4.1.

    Reads ``"canvas"``, ``"reference"`` (packed uint8 ``[..., P]``), ``"pen"`` (int64 ``[..., 2]``,
    ``(x, y)``) and ``"pen_down"`` (bool ``[..., 1]``) with any leading batch dimensions. The local
    patch is centred on the pen and pads outside the canvas with background (0). The paper's local
    stream is the generated canvas' patch (``C = 1``); ``local_reference`` adds the reference's patch
    as a second channel (``C = 2``), which shows the agent at full resolution where the ink it should
    follow lies around the pen.
    """
    generated = canvas.unpack_canvas(td.get("canvas"), canvas_size).to(torch.float32)
    reference = canvas.unpack_canvas(td.get("reference"), canvas_size).to(torch.float32)
    pen = td.get("pen")
    pen_down = td.get("pen_down").to(torch.float32)
    return (
        torch.stack(
            [
                generated,
                reference,
                distance_map(pen, canvas_size),
                pen_down.unsqueeze(-1).expand_as(generated),
            ],
            dim=-3,
        ),
        torch.stack([local_patch(image, pen, patch_size) for image in (generated, reference)[: 1 + local_reference]], dim=-3),
    )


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
