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

Inputs beyond the paper (``conf/model``, all off in ``+experiment=paper``): the reference's patch in
the local stream, a remaining-ink channel (reference AND NOT canvas) in both streams, coordinate
planes in the global stream, and time features (share of the episode left, reward phase) fed to
FC 512 beside the convolution features, since episodes end after ``total_strokes`` steps and switch
reward at ``pixel_strokes``: without them the network cannot tell states that differ only in the
step count, and its TD targets are not a function of what it sees.

The 242 outputs follow :func:`torchrl_sketch.canvas.encode_action`: reshaped to ``[2, 11, 11]`` they
are (pen up/down, patch row, patch column), aligned with the local patch.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn
from torchrl.data import Categorical
from torchrl.modules import QValueActor

from torchrl_sketch.canvas import CANVAS_SIZE, NUM_ACTIONS, PATCH_SIZE
from torchrl_sketch.envs.observation import expand_observation, stream_channels, time_features
from torchrl_sketch.runs import load_checkpoint

OBSERVATION_KEYS = ("canvas", "reference", "pen", "pen_down", "step_count")
"""The environment's compact keys the actor reads (the streams are expanded inside the network)."""


def conv_out(size: int, kernel: int, stride: int) -> int:
    """Side of a valid (unpadded) convolution's output."""
    return (size - kernel) // stride + 1


class QNetwork(nn.Module):
    """Global network + local network + output network of Table 1, on expanded streams.

    ``forward(global_stream [B, C, M, M], local_patch [B, c, N, N], time [B, 2] | None) -> Q-values [B, 242]``.
    The defaults are Table 1 with the paper's inputs (``C = 4``, ``c = 1``, no time features);
    ``conf/model`` sets every option (see :func:`torchrl_sketch.envs.observation.expand_observation`
    and :func:`~torchrl_sketch.envs.observation.time_features`). :attr:`options` records them, so a
    checkpoint rebuilds the same network.
    """

    def __init__(
        self,
        canvas_size: int = CANVAS_SIZE,
        patch_size: int = PATCH_SIZE,
        num_actions: int = NUM_ACTIONS,
        hidden_size: int = 512,
        hidden_activation: bool = True,
        local_reference: bool = False,
        remaining_ink: bool = False,
        coordinates: bool = False,
        time_features: bool = False,
        total_strokes: int = 150,
        pixel_strokes: int = 100,
    ) -> None:
        super().__init__()
        self.options = dict(
            canvas_size=canvas_size, patch_size=patch_size, num_actions=num_actions, hidden_size=hidden_size,
            hidden_activation=hidden_activation, local_reference=local_reference, remaining_ink=remaining_ink,
            coordinates=coordinates, time_features=time_features, total_strokes=total_strokes, pixel_strokes=pixel_strokes,
        )
        global_channels, local_channels = stream_channels(local_reference, remaining_ink, coordinates)
        self.global_network = nn.Sequential(
            nn.Conv2d(global_channels, 32, kernel_size=8, stride=4),
            nn.ReLU(),
            nn.Conv2d(32, 64, kernel_size=4, stride=2),
            nn.ReLU(),
            nn.Conv2d(64, 64, kernel_size=3, stride=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        self.local_network = nn.Sequential(
            nn.Conv2d(local_channels, 128, kernel_size=patch_size, stride=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        side = conv_out(conv_out(conv_out(canvas_size, 8, 4), 4, 2), 3, 1)
        if side < 1:
            raise ValueError(f"canvas_size={canvas_size} is too small for the global network (needs >= 36)")
        self.output_network = nn.Sequential(
            nn.Linear(64 * side * side + 128 + 2 * time_features, hidden_size),
            nn.ReLU() if hidden_activation else nn.Identity(),
            nn.Linear(hidden_size, num_actions),
        )
        # A memory layout, not a change of arithmetic: channels-last convolutions run ~1.3x faster on
        # this project's CPUs (oneDNN); expand_observation builds the global stream in that layout.
        self.global_network.to(memory_format=torch.channels_last)

    def forward(self, global_stream: torch.Tensor, local_patch: torch.Tensor, time: torch.Tensor | None = None) -> torch.Tensor:
        return self.output_network[-1](self.hidden(global_stream, local_patch, time))

    def hidden(self, global_stream: torch.Tensor, local_patch: torch.Tensor, time: torch.Tensor | None = None) -> torch.Tensor:
        """The FC 512 activations, the features every Q-value is an affine function of."""
        global_stream = global_stream.contiguous(memory_format=torch.channels_last)
        features = [self.global_network(global_stream), self.local_network(local_patch)]
        if self.options["time_features"]:
            features.append(time.to(features[0].dtype))
        return self.output_network[:-1](torch.cat(features, dim=-1))

    def expand(self, td, dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """The network's three inputs from compact observations (``OBSERVATION_KEYS``, batch ``[B]``)."""
        return expand_streams(self.options, td, dtype)


def expand_streams(options: dict, td, dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Global stream, local patch and time features (or None) of a network built with :attr:`QNetwork.options`."""
    global_stream, local = expand_observation(
        td, options["canvas_size"], options["patch_size"], options["local_reference"], options["remaining_ink"],
        options["coordinates"], dtype,
    )
    time = (time_features(td.get("step_count"), options["total_strokes"], options["pixel_strokes"])
            if options["time_features"] else None)
    return global_stream, local, time


def make_qnetwork(model_cfg, env_cfg) -> QNetwork:
    """The Q-network ``conf/model`` describes, its time features on the episode of ``conf/env``."""
    return QNetwork(
        canvas_size=int(env_cfg.canvas_size),
        hidden_activation=bool(model_cfg.hidden_activation),
        local_reference=bool(model_cfg.local_reference),
        remaining_ink=bool(model_cfg.remaining_ink),
        coordinates=bool(model_cfg.coordinates),
        time_features=bool(model_cfg.time_features),
        total_strokes=int(env_cfg.total_strokes),
        pixel_strokes=int(env_cfg.pixel_strokes),
    )


class SketchQNetwork(nn.Module):
    """:class:`QNetwork` fed from the environment's compact observation (``OBSERVATION_KEYS``).

    The replay buffer stores bit-packed canvases (882 bytes) instead of 4 x 84 x 84 floats; the
    streams are expanded here, on the network's device, for every forward pass. Any leading batch
    shape is accepted. ``bf16=True`` builds the streams in bfloat16 and runs the network up to its
    FC 512 features under ``torch.autocast``; the last, affine layer runs in float32: Q-values of
    returns around 10 would otherwise be rounded to bf16's 1/16 there, coarser than the gaps between
    the best actions, and the greedy policy would depend on the rounding.
    ``compile=True`` runs expansion and network through ``torch.compile``, which fuses the
    expansion's many small tensor operations (python -m torchrl_sketch.bench learner).
    """

    def __init__(self, qnet: QNetwork, bf16: bool = False, compile: bool = False) -> None:
        super().__init__()
        self.qnet = qnet
        self.bf16 = bf16
        self._q_values = torch.compile(self._expand_and_evaluate) if compile else self._expand_and_evaluate

    def _expand_and_evaluate(self, *inputs: torch.Tensor) -> torch.Tensor:
        observation = {key: x.reshape(-1, x.shape[-1]) for key, x in zip(OBSERVATION_KEYS, inputs)}
        streams = self.qnet.expand(observation, torch.bfloat16 if self.bf16 else torch.float32)
        with torch.autocast(inputs[0].device.type, dtype=torch.bfloat16, enabled=self.bf16):
            hidden = self.qnet.hidden(*streams)
        return self.qnet.output_network[-1](hidden.float())

    def forward(
        self, canvas: torch.Tensor, reference: torch.Tensor, pen: torch.Tensor, pen_down: torch.Tensor,
        step_count: torch.Tensor,
    ) -> torch.Tensor:
        q_values = self._q_values(canvas, reference, pen, pen_down, step_count)
        return q_values.reshape(*canvas.shape[:-1], -1)


def make_qvalue_actor(
    qnet: QNetwork | None = None, device: torch.device | str = "cpu", bf16: bool = False, compile: bool = False,
    avoid_revisits: bool = False,
) -> QValueActor:
    """Greedy TorchRL actor over the 242 actions.

    Reads ``OBSERVATION_KEYS`` and writes ``"action_value"`` [.., 242], ``"action"`` (int64, the argmax)
    and ``"chosen_action_value"``. Wrap it with ``EGreedyModule`` for exploration; pass it to
    ``DQNLoss`` as the value network. ``qnet`` defaults to a freshly initialised :class:`QNetwork`.
    ``avoid_revisits``: the argmax also reads the environment's ``"action_mask"`` and never takes a
    pen-up move back to where the pen has stood since the canvas last changed
    (:attr:`torchrl_sketch.envs.SketchEnv.visited`), so the greedy agent cannot cycle without drawing.
    """
    qnet = QNetwork() if qnet is None else qnet
    return qvalue_actor_of(SketchQNetwork(qnet, bf16=bf16, compile=compile).to(device), avoid_revisits)


def qvalue_actor_of(network: SketchQNetwork, avoid_revisits: bool) -> QValueActor:
    """The greedy actor of :func:`make_qvalue_actor` around an existing network (its parameters shared)."""
    device = network.qnet.output_network[-1].weight.device
    return QValueActor(
        network,
        in_keys=list(OBSERVATION_KEYS),
        spec=Categorical(network.qnet.output_network[-1].out_features, device=device),
        action_space="categorical",
        action_mask_key="action_mask" if avoid_revisits else None,
    )


def avoids_revisits(actor: QValueActor) -> bool:
    """Whether the actor's argmax follows the environment's ``"action_mask"`` (:func:`make_qvalue_actor`)."""
    return actor.module[-1].action_mask_key is not None


def agent_state(actor: QValueActor) -> dict:
    """What an agent checkpoint holds of the actor: its weights, the options that rebuild the network,
    and whether it avoids revisits."""
    return {"actor": actor.state_dict(), "network": dict(actor.module[0].module.qnet.options),
            "avoid_revisits": avoids_revisits(actor)}


def load_agent(path: str | Path, device: torch.device | str = "cpu", bf16: bool = False, compile: bool = False,
               avoid_revisits: bool | None = None) -> QValueActor:
    """The greedy Q-value actor of an agent or pre-training checkpoint.

    Agent checkpoints (Double-DQN) hold the actor's state dict under ``"actor"``; pre-training
    checkpoints hold the bare Q-network's under ``"qnet"``. ``"network"`` holds the
    :attr:`QNetwork.options` it was built with; checkpoints written before those options existed
    are rebuilt as the paper's network, with ``pretrain.hidden_activation`` from their config and the
    reference patch when their local network's weights show two input channels.
    """
    path = Path(path)
    checkpoint = load_checkpoint(path, device)
    if not isinstance(checkpoint, dict) or not {"actor", "qnet"} & set(checkpoint):
        keys = sorted(checkpoint) if isinstance(checkpoint, dict) else type(checkpoint).__name__
        raise ValueError(f"{path} is not an agent checkpoint: expected a dict with key 'actor' or 'qnet', got {keys}")
    weights = checkpoint.get("actor", checkpoint.get("qnet"))
    options = checkpoint.get("network")
    if options is None:
        legacy = (checkpoint.get("config") or {}).get("pretrain") or {}
        local_weight = next(value for key, value in weights.items() if key.endswith("local_network.0.weight"))
        options = dict(hidden_activation=bool(legacy.get("hidden_activation", True)), local_reference=local_weight.shape[1] == 2)
    qnet = QNetwork(**options)
    if avoid_revisits is None:
        avoid_revisits = bool(checkpoint.get("avoid_revisits", False))
    if "actor" in checkpoint:
        actor = make_qvalue_actor(qnet, device=device, bf16=bf16, compile=compile, avoid_revisits=avoid_revisits)
        actor.load_state_dict(checkpoint["actor"])
    else:
        qnet.load_state_dict(checkpoint["qnet"])
        actor = make_qvalue_actor(qnet, device=device, bf16=bf16, compile=compile, avoid_revisits=avoid_revisits)
    return actor.eval()
