"""The paper's Q-network (Table 1) and the TorchRL actor that reads the environment's observations.

Architecture (input shapes for ``M = 84``, ``N = 11``)::

    global stream [4, 84, 84] -> conv 32@8x8/4 -> ReLU -> [32, 20, 20]
                               -> conv 64@4x4/2 -> ReLU -> [64, 9, 9]
                               -> conv 64@3x3/1 -> ReLU -> [64, 7, 7] -> flatten 3136
    local patch   [1, 11, 11] -> conv 128@11x11/1 -> ReLU -> [128, 1, 1] -> flatten 128
    concat 3264 -> FC 512 -> ReLU -> FC 242 (linear Q-values)

Activations. Table 1 gives only layer sizes; the convolutions use ReLU as in the DQN of Mnih et al.
(2015) and Zhou et al. (2018), which this network follows. The text calls FC 512 a layer "with a
linear activation"; we read "linear" as the layer *type* (fully connected, Keras' ``Dense``/"linear"
layer) and put a ReLU after it, because two stacked affine layers without a non-linearity collapse
into one affine map: FC 512 would then add 1.7 M parameters and no capacity, a bottleneck of rank
512 at most. The last layer is affine, as Q-values are unbounded. ``hidden_activation`` switches
FC 512's activation off for those who want the literal reading.

Local stream. The paper's local network sees the generated canvas' patch only. ``local_reference``
gives it the reference's patch as a second input channel (an option beyond the paper, off by
default): the agent then sees at pixel resolution which reference ink around the pen is still to be
drawn, instead of having to locate it through the stride-4 global network.

The 242 outputs follow :func:`torchrl_sketch.canvas.encode_action`: reshaped to ``[2, 11, 11]`` they
are (pen up/down, patch row, patch column), aligned with the local patch.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Categorical
from torchrl.modules import QValueActor

from torchrl_sketch.canvas import CANVAS_SIZE, NUM_ACTIONS, PATCH_SIZE
from torchrl_sketch.envs.observation import expand_observation
from torchrl_sketch.runs import load_checkpoint

OBSERVATION_KEYS = ("canvas", "reference", "pen", "pen_down")
"""The environment's compact keys the actor reads (the streams are expanded inside the network)."""


def _conv_out(size: int, kernel: int, stride: int) -> int:
    return (size - kernel) // stride + 1


class QNetwork(nn.Module):
    """Global network + local network + output network of Table 1, on expanded streams.

    ``forward(global_stream [B, 4, M, M], local_patch [B, 1, N, N]) -> Q-values [B, 242]``.
    """

    def __init__(
        self,
        canvas_size: int = CANVAS_SIZE,
        patch_size: int = PATCH_SIZE,
        num_actions: int = NUM_ACTIONS,
        hidden_size: int = 512,
        hidden_activation: bool = True,
        local_reference: bool = False,
    ) -> None:
        super().__init__()
        self.local_reference = local_reference
        self.global_network = nn.Sequential(
            nn.Conv2d(4, 32, kernel_size=8, stride=4),
            nn.ReLU(),
            nn.Conv2d(32, 64, kernel_size=4, stride=2),
            nn.ReLU(),
            nn.Conv2d(64, 64, kernel_size=3, stride=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        self.local_network = nn.Sequential(
            nn.Conv2d(1 + local_reference, 128, kernel_size=patch_size, stride=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        side = _conv_out(_conv_out(_conv_out(canvas_size, 8, 4), 4, 2), 3, 1)
        if side < 1:
            raise ValueError(f"canvas_size={canvas_size} is too small for the global network (needs >= 36)")
        self.output_network = nn.Sequential(
            nn.Linear(64 * side * side + 128, hidden_size),
            nn.ReLU() if hidden_activation else nn.Identity(),
            nn.Linear(hidden_size, num_actions),
        )

    def forward(self, global_stream: torch.Tensor, local_patch: torch.Tensor) -> torch.Tensor:
        features = torch.cat([self.global_network(global_stream), self.local_network(local_patch)], dim=-1)
        return self.output_network(features)


class SketchQNetwork(nn.Module):
    """:class:`QNetwork` fed from the environment's compact observation (``OBSERVATION_KEYS``).

    The replay buffer stores bit-packed canvases (882 bytes) instead of 4 x 84 x 84 floats; the
    streams are expanded here, on the network's device, for every forward pass. Any leading batch
    shape is accepted. ``bf16=True`` runs the network under ``torch.autocast`` in bfloat16 and
    returns float32 Q-values, so losses and argmax stay in full precision.

    The streams of the last call are kept and reused when the very same input tensors come back
    unmodified (same objects, same version counters): Double-DQN evaluates the next state with the
    online and the target parameters, and this saves one of its three expansions.
    """

    def __init__(self, qnet: QNetwork, bf16: bool = False) -> None:
        super().__init__()
        self.qnet = qnet
        self.bf16 = bf16
        self._cached_inputs: tuple[tuple[torch.Tensor, int], ...] = ()
        self._cached_streams: tuple[torch.Tensor, torch.Tensor] | None = None

    def _streams(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cached = self._cached_inputs
        if len(cached) == len(inputs) and all(x is c and x._version == v for x, (c, v) in zip(inputs, cached)):
            return self._cached_streams
        canvas, reference, pen, pen_down = inputs
        observation = TensorDict(
            canvas=canvas.reshape(-1, canvas.shape[-1]),
            reference=reference.reshape(-1, reference.shape[-1]),
            pen=pen.reshape(-1, pen.shape[-1]),
            pen_down=pen_down.reshape(-1, pen_down.shape[-1]),
            batch_size=[canvas.shape[:-1].numel()],
        )
        self._cached_streams = expand_observation(observation, local_reference=self.qnet.local_reference)
        self._cached_inputs = tuple((x, x._version) for x in inputs)
        return self._cached_streams

    def forward(
        self, canvas: torch.Tensor, reference: torch.Tensor, pen: torch.Tensor, pen_down: torch.Tensor
    ) -> torch.Tensor:
        batch_shape = canvas.shape[:-1]
        global_stream, local_patch = self._streams(canvas, reference, pen, pen_down)
        with torch.autocast(canvas.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            q_values = self.qnet(global_stream, local_patch)
        return q_values.float().reshape(*batch_shape, -1)


def make_qvalue_actor(
    qnet: QNetwork | None = None, device: torch.device | str = "cpu", bf16: bool = False
) -> QValueActor:
    """Greedy TorchRL actor over the 242 actions.

    Reads ``OBSERVATION_KEYS`` and writes ``"action_value"`` [.., 242], ``"action"`` (int64, the argmax)
    and ``"chosen_action_value"``. Wrap it with ``EGreedyModule`` for exploration; pass it to
    ``DQNLoss`` as the value network. ``qnet`` defaults to a freshly initialised :class:`QNetwork`.
    """
    qnet = QNetwork() if qnet is None else qnet
    module = SketchQNetwork(qnet, bf16=bf16).to(device)
    return QValueActor(
        module,
        in_keys=list(OBSERVATION_KEYS),
        spec=Categorical(qnet.output_network[-1].out_features, device=device),
        action_space="categorical",
    )


def load_agent(path: str | Path, device: torch.device | str = "cpu", bf16: bool = False) -> QValueActor:
    """The greedy Q-value actor of an agent or pre-training checkpoint.

    Agent checkpoints (Double-DQN) hold the actor's state dict under ``"actor"``; pre-training
    checkpoints hold the bare Q-network's under ``"qnet"``. Either way the network is rebuilt with the
    ``pretrain.hidden_activation`` it was trained with (default: on), as it has no weights to show it;
    whether its local stream holds the reference patch follows from the local network's weights.
    """
    path = Path(path)
    checkpoint = load_checkpoint(path, device)
    if not isinstance(checkpoint, dict) or not {"actor", "qnet"} & set(checkpoint):
        keys = sorted(checkpoint) if isinstance(checkpoint, dict) else type(checkpoint).__name__
        raise ValueError(f"{path} is not an agent checkpoint: expected a dict with key 'actor' or 'qnet', got {keys}")
    pretrain_config = (checkpoint.get("config") or {}).get("pretrain") or {}
    weights = checkpoint.get("actor", checkpoint.get("qnet"))
    local_weight = next(value for key, value in weights.items() if key.endswith("local_network.0.weight"))
    qnet = QNetwork(
        hidden_activation=bool(pretrain_config.get("hidden_activation", True)), local_reference=local_weight.shape[1] == 2
    )
    if "actor" in checkpoint:
        actor = make_qvalue_actor(qnet, device=device, bf16=bf16)
        actor.load_state_dict(checkpoint["actor"])
    else:
        qnet.load_state_dict(checkpoint["qnet"])
        actor = make_qvalue_actor(qnet, device=device, bf16=bf16)
    return actor.eval()
