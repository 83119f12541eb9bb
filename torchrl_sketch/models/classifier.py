"""The sketch classifier and the reward ``Theta`` it provides (paper Eq. 4).

In the last phase of an episode (``pixel_strokes <= k < total_strokes``) the agent is rewarded by
``Theta``, the classifier's probability of the sketch's true category on the current canvas. The
paper uses the network of Fernandez-Fernandez et al. (2019), "Quick, Stat!", whose exact layers are
not published; :class:`SketchClassifier` is a small CNN in its spirit, sized for this project's
needs (see its docstring).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from torchrl_sketch.canvas import CANVAS_SIZE, packed_size, unpack_canvas

CHECKPOINT_FORMAT = "torchrl_sketch.classifier/1"


class SketchClassifier(nn.Module):
    """A small CNN that names the category of a binary ``M x M`` canvas.

    Architecture: an optional ``input_pool x input_pool`` average pooling of the canvas, a
    ``first_kernel`` convolution with stride ``first_stride``, then 3x3 convolutions, each followed by
    batch norm, ReLU and 2x2 max pooling (``channels`` feature maps), global average pooling, dropout
    and one linear layer to the category logits. The 13-category classifier
    (``conf/classifier/default.yaml``) starts with a 5x5 stride-2 convolution (84 -> 42 -> 21 -> 10 -> 5
    pixels); the 345-category one (``conf/classifier/all.yaml``) averages 3x3 pixel blocks first
    (84 -> 28: the 2-pixel lines become grey 1-pixel ones, like Quick, Draw!'s own 28x28 bitmaps), so
    twice the widths cost about as much as the small network at full resolution.

    Why this shape: ``Theta`` is evaluated on every environment of a batch at every step of the last
    phase, on CPU in CI, so the network must score 1024 canvases in under a second on 2 cores; about 100K
    parameters do that and ship in under 1 MB. The strided first layer is where the cost is saved
    (one-pixel lines on a mostly empty canvas carry little detail at full resolution). Global
    average pooling keeps the parameter count independent of the canvas size and makes the
    classifier tolerant of where on the canvas the agent drew, like the small random shifts it is
    trained with. Batch norm and dropout let it train quickly from a few hundred sketches per
    category without over-fitting.
    """

    def __init__(
        self,
        num_classes: int,
        channels: Sequence[int] = (16, 32, 64, 128),
        dropout: float = 0.3,
        canvas_size: int = CANVAS_SIZE,
        input_pool: int = 1,
        first_kernel: int = 5,
        first_stride: int = 2,
    ) -> None:
        super().__init__()
        if num_classes < 2:
            raise ValueError(f"a classifier needs at least 2 categories, got num_classes={num_classes}")
        if len(channels) < 1:
            raise ValueError("channels must list at least one convolution width")
        self.num_classes = int(num_classes)
        self.channels = tuple(int(c) for c in channels)
        self.dropout = float(dropout)
        self.canvas_size = int(canvas_size)
        self.input_pool, self.first_kernel, self.first_stride = int(input_pool), int(first_kernel), int(first_stride)
        if min(self.input_pool, self.first_kernel, self.first_stride) < 1:
            raise ValueError(
                f"input_pool, first_kernel and first_stride must be >= 1, got "
                f"{self.input_pool}, {self.first_kernel}, {self.first_stride}"
            )
        layers: list[nn.Module] = [nn.AvgPool2d(self.input_pool)] if self.input_pool > 1 else []
        in_channels = 1
        for index, width in enumerate(self.channels):
            kernel, stride = (self.first_kernel, self.first_stride) if index == 0 else (3, 1)
            layers += [
                nn.Conv2d(in_channels, width, kernel, stride, kernel // 2, bias=False),
                nn.BatchNorm2d(width),
                nn.ReLU(inplace=True),
                nn.MaxPool2d(2),
            ]
            in_channels = width
        self.features = nn.Sequential(*layers)
        self.head = nn.Sequential(
            nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Dropout(self.dropout), nn.Linear(in_channels, self.num_classes)
        )

    def forward(self, canvas: torch.Tensor) -> torch.Tensor:
        """Category logits ``[B, num_classes]`` of canvases ``[B, 1, M, M]`` (ink 1, background 0)."""
        return self.head(self.features(canvas))

    def hyperparameters(self) -> dict[str, Any]:
        """The constructor arguments, stored in checkpoints to rebuild the same network."""
        return {
            "num_classes": self.num_classes,
            "channels": list(self.channels),
            "dropout": self.dropout,
            "canvas_size": self.canvas_size,
            "input_pool": self.input_pool,
            "first_kernel": self.first_kernel,
            "first_stride": self.first_stride,
        }


def canvas_input(packed: torch.Tensor, canvas_size: int = CANVAS_SIZE) -> torch.Tensor:
    """Network input ``float [B, 1, M, M]`` from bit-packed canvases ``uint8 [B, ceil(M*M/8)]``."""
    return unpack_canvas(packed, canvas_size).unsqueeze(-3).float()


class ClassifierReward:
    """``Theta``: the classifier's probability of each sketch's true category on its current canvas.

    ``theta(canvas_packed uint8 [B, 882], category int64 [B]) -> float32 [B]`` in ``[0, 1]``, computed
    in one batched forward pass without gradients, with the network in evaluation mode (dropout
    off, batch-norm running statistics), on the device of the canvases: the network follows the
    environment's device the first time it sees it (or call :meth:`to` up front).

    ``category`` indexes ``env_categories`` (the list the references were built with) when given,
    else the classifier's own ``categories``; the names are mapped onto the classifier's outputs, so
    an environment over the 8 training categories can use a classifier trained on all 13.

    Empty canvas: the classifier is trained with a few empty canvases whose target is the uniform
    distribution, so ``Theta`` of a blank canvas is close to ``1 / num_classes`` for every category
    and drawing nothing earns no classification reward.
    """

    def __init__(
        self,
        model: SketchClassifier,
        categories: Sequence[str],
        env_categories: Sequence[str] | None = None,
    ) -> None:
        self.categories = list(categories)
        if len(self.categories) != model.num_classes:
            raise ValueError(
                f"the classifier has {model.num_classes} outputs but {len(self.categories)} category names were given"
            )
        self.env_categories = list(self.categories if env_categories is None else env_categories)
        missing = [name for name in self.env_categories if name not in self.categories]
        if missing:
            raise ValueError(
                f"the classifier does not know the categories {missing}; it was trained on {self.categories}"
            )
        self.model = model.eval()
        self.device = next(model.parameters()).device
        self.index_map = torch.tensor(
            [self.categories.index(name) for name in self.env_categories], dtype=torch.int64, device=self.device
        )
        self.packed_size = packed_size(model.canvas_size)

    def to(self, device: torch.device | str) -> ClassifierReward:
        """Move the network to ``device`` (the environment's); returns ``self``."""
        self.device = torch.device(device)
        self.model.to(self.device)
        self.index_map = self.index_map.to(self.device)
        return self

    def __call__(self, canvas_packed: torch.Tensor, category: torch.Tensor) -> torch.Tensor:
        self._check(canvas_packed, category)
        if canvas_packed.device != self.device:
            self.to(canvas_packed.device)
        with torch.inference_mode():
            logits = self.model(canvas_input(canvas_packed, self.model.canvas_size))
            probabilities = logits.float().softmax(-1)
            target = self.index_map[category.long()]
            return probabilities.gather(-1, target.unsqueeze(-1)).squeeze(-1).clone()

    def _check(self, canvas_packed: torch.Tensor, category: torch.Tensor) -> None:
        if canvas_packed.dtype != torch.uint8 or canvas_packed.ndim != 2 or canvas_packed.shape[-1] != self.packed_size:
            raise ValueError(
                f"canvas_packed must be uint8 [B, {self.packed_size}] (bit-packed canvases), "
                f"got {canvas_packed.dtype} {list(canvas_packed.shape)}"
            )
        if category.shape != canvas_packed.shape[:1]:
            raise ValueError(
                f"category must have shape [B] = {list(canvas_packed.shape[:1])} to match the canvases, "
                f"got {list(category.shape)}"
            )
        if category.dtype.is_floating_point or category.dtype == torch.bool:
            raise ValueError(f"category must be an integer tensor, got {category.dtype}")
        if len(category) and (int(category.min()) < 0 or int(category.max()) >= len(self.env_categories)):
            raise ValueError(
                f"category indices must lie in [0, {len(self.env_categories)}) "
                f"(index into {self.env_categories}), got values in [{int(category.min())}, {int(category.max())}]"
            )


def save_classifier(
    path: str | os.PathLike,
    model: SketchClassifier,
    categories: Sequence[str],
    config: dict[str, Any] | None = None,
    metrics: dict[str, Any] | None = None,
) -> Path:
    """Write a checkpoint atomically (temporary file + ``os.replace``): a crash never leaves half a file.

    The checkpoint holds the network's hyper-parameters and weights, the category names in output
    order, the training configuration and the final test metrics.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    checkpoint = {
        "format": CHECKPOINT_FORMAT,
        "model": model.hyperparameters(),
        "state_dict": {name: tensor.detach().cpu() for name, tensor in model.state_dict().items()},
        "categories": list(categories),
        "config": config or {},
        "metrics": metrics or {},
    }
    temporary = path.with_name(f".{path.name}.tmp")
    torch.save(checkpoint, temporary)
    os.replace(temporary, path)
    return path


def load_classifier(
    path: str | os.PathLike, map_location: torch.device | str = "cpu"
) -> tuple[SketchClassifier, dict[str, Any]]:
    """The network (in evaluation mode, on ``map_location``) and the checkpoint dictionary of ``path``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no classifier checkpoint at {path}")
    checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    if not isinstance(checkpoint, dict) or checkpoint.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a classifier checkpoint (expected format {CHECKPOINT_FORMAT!r})")
    model = SketchClassifier(**checkpoint["model"])
    model.load_state_dict(checkpoint["state_dict"])
    return model.to(map_location).eval(), checkpoint


def check_classifier_knows(path: str | os.PathLike, categories: Sequence[str]) -> None:
    """Raise a ValueError naming the categories the classifier at ``path`` has no output for.

    Theta needs the true category's probability, so every category an agent trains on must be one
    of the classifier's: ``checkpoints/classifier_all.pt`` knows all 345.
    """
    known = load_classifier(path)[1]["categories"]
    missing = [name for name in categories if name not in known]
    if missing:
        raise ValueError(
            f"the classifier {path} (stages.classifier) does not know the train categories {missing}; it knows "
            f"{len(known)}: {', '.join(known)}. checkpoints/classifier_all.pt knows every Quick, Draw! category"
        )


def load_classifier_reward(
    path: str | os.PathLike,
    env_categories: Sequence[str] | None = None,
    device: torch.device | str = "cpu",
) -> ClassifierReward:
    """``Theta`` from a checkpoint of :func:`save_classifier`, on ``device``.

    Pass the category list the environment's references were built with as ``env_categories``
    whenever it is not the classifier's own list (e.g. the 8 training categories).
    """
    model, checkpoint = load_classifier(path, map_location=device)
    return ClassifierReward(model, checkpoint["categories"], env_categories)
