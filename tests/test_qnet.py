"""The paper's Q-network (Table 1) and its TorchRL actor on real environment observations."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from torchrl_sketch.canvas import NUM_ACTIONS
from torchrl_sketch.data import PAPER_CATEGORIES, build_references, load_category
from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.models import OBSERVATION_KEYS, QNetwork, SketchQNetwork, make_qvalue_actor

torch.set_num_threads(1)


def _conv_params(c_in: int, c_out: int, kernel: int) -> int:
    return c_in * c_out * kernel * kernel + c_out


def _fc_params(n_in: int, n_out: int) -> int:
    return n_in * n_out + n_out


def test_layer_shapes_and_parameter_count_follow_table_1():
    qnet = QNetwork()
    global_stream, local_patch = torch.zeros(3, 4, 84, 84), torch.zeros(3, 1, 11, 11)
    shapes = []
    x = global_stream
    for layer in qnet.global_network:
        x = layer(x)
        if isinstance(layer, nn.Conv2d):
            shapes.append(tuple(x.shape[1:]))
    assert shapes == [(32, 20, 20), (64, 9, 9), (64, 7, 7)]
    assert qnet.local_network(local_patch).shape == (3, 128)
    assert qnet(global_stream, local_patch).shape == (3, NUM_ACTIONS)
    # 84 -> 20 -> 9 -> 7 after the global convolutions, 11 -> 1 after the local one.
    expected = (
        _conv_params(4, 32, 8)
        + _conv_params(32, 64, 4)
        + _conv_params(64, 64, 3)
        + _conv_params(1, 128, 11)
        + _fc_params(64 * 7 * 7 + 128, 512)
        + _fc_params(512, 242)
    )
    assert sum(p.numel() for p in qnet.parameters()) == expected == 1_889_426


def test_fc512_is_followed_by_relu_unless_switched_off():
    assert isinstance(QNetwork().output_network[1], nn.ReLU)
    assert isinstance(QNetwork(hidden_activation=False).output_network[1], nn.Identity)


def test_too_small_canvas_is_rejected():
    with pytest.raises(ValueError, match="canvas_size=20"):
        QNetwork(canvas_size=20)


@pytest.fixture(scope="module")
def real_env(quickdraw_root):
    drawings = [d for category in ("book", "sun") for d in load_category(quickdraw_root, category, limit=3)]
    references = build_references(drawings, PAPER_CATEGORIES)
    return SketchEnv(references, batch_size=5, pixel_strokes=4, total_strokes=4, seed=0)


def test_actor_reads_env_reset_and_writes_valid_greedy_actions(real_env):
    torch.manual_seed(0)
    actor = make_qvalue_actor()
    td = actor(real_env.reset())
    assert td["action_value"].shape == (5, NUM_ACTIONS) and td["action_value"].dtype == torch.float32
    assert td["action"].shape == (5,) and td["action"].dtype == torch.int64
    assert torch.equal(td["action"], td["action_value"].argmax(-1))
    assert torch.equal(td["chosen_action_value"].squeeze(-1), td["action_value"].amax(-1))
    rollout = real_env.rollout(4, actor)
    assert rollout["action"].shape == (5, 4)
    assert ((rollout["action"] >= 0) & (rollout["action"] < NUM_ACTIONS)).all()


def test_actor_accepts_extra_batch_dimensions(real_env):
    actor = make_qvalue_actor()
    td = real_env.reset()
    stacked = torch.stack([td, td], dim=0)
    out = actor(stacked)
    assert out["action_value"].shape == (2, 5, NUM_ACTIONS)
    assert torch.allclose(out["action_value"][0], out["action_value"][1])


def test_bf16_autocast_returns_float32_close_to_fp32(real_env):
    torch.manual_seed(0)
    qnet = QNetwork()
    td = real_env.reset()
    fp32 = make_qvalue_actor(qnet)(td.clone())["action_value"]
    bf16 = make_qvalue_actor(qnet, bf16=True)(td.clone())["action_value"]
    assert bf16.dtype == torch.float32
    assert torch.allclose(bf16, fp32, atol=0.02 * fp32.abs().max().item() + 1e-3)
    assert not torch.equal(bf16, fp32)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_actor_runs_on_cuda(quickdraw_root):
    drawings = load_category(quickdraw_root, "book", limit=2)
    env = SketchEnv(build_references(drawings, PAPER_CATEGORIES), batch_size=2, device="cuda", pixel_strokes=2, total_strokes=2)
    td = make_qvalue_actor(device="cuda")(env.reset())
    assert td["action"].device.type == "cuda"


def test_streams_are_reused_only_for_unmodified_inputs(real_env):
    torch.manual_seed(0)
    network = SketchQNetwork(QNetwork())
    td = real_env.reset().clone()
    inputs = [td[key] for key in OBSERVATION_KEYS]
    first = network(*inputs)
    assert torch.equal(network(*inputs), first)
    td["pen_down"].logical_not_()
    changed = network(*inputs)
    assert torch.equal(changed, SketchQNetwork(network.qnet)(*[td[key].clone() for key in OBSERVATION_KEYS]))
    assert not torch.equal(changed, first)


def test_local_reference_adds_the_reference_patch_and_survives_a_checkpoint(real_env, tmp_path):
    from torchrl_sketch import canvas
    from torchrl_sketch.envs import expand_observation
    from torchrl_sketch.envs.observation import local_patch
    from torchrl_sketch.models import load_agent
    from torchrl_sketch.runs import save_checkpoint

    td = real_env.reset()
    _, paper_local = expand_observation(td)
    _, local = expand_observation(td, local_reference=True)
    reference = canvas.unpack_canvas(td["reference"]).float()
    assert paper_local.shape[-3] == 1 and local.shape[-3] == 2
    assert torch.equal(local[:, 0], paper_local[:, 0])
    assert torch.equal(local[:, 1], local_patch(reference, td["pen"]))
    assert local[:, 1].sum() > 0, "the pen starts on the reference's first point"

    qnet = QNetwork(local_reference=True)
    assert qnet.local_network[0].in_channels == 2
    actor = make_qvalue_actor(qnet)
    save_checkpoint(tmp_path / "agent.pt", {"actor": actor.state_dict()})
    restored = load_agent(tmp_path / "agent.pt")
    assert torch.equal(restored(td.clone())["action_value"], actor(td.clone())["action_value"])


def test_avoid_revisits_follows_the_action_mask_and_survives_a_checkpoint(real_env, tmp_path):
    from torchrl_sketch import canvas
    from torchrl_sketch.models import load_agent
    from torchrl_sketch.models.qnet import agent_state, avoids_revisits

    td = real_env.reset()
    stay = int(canvas.encode_action(0, 0, 0))
    qnet = QNetwork()
    with torch.no_grad():  # every state's best action: staying pen-up, which the reset mask rules out
        qnet.output_network[-1].weight.zero_()
        qnet.output_network[-1].bias.copy_(torch.linspace(0, 1, NUM_ACTIONS))
        qnet.output_network[-1].bias[stay] = 2.0
    plain, masked = make_qvalue_actor(qnet), make_qvalue_actor(qnet, avoid_revisits=True)
    assert (plain(td.clone())["action"] == stay).all()
    chosen = masked(td.clone())["action"]
    assert (chosen == NUM_ACTIONS - 1).all(), "the best action the mask leaves open"
    assert td["action_mask"].gather(-1, chosen.unsqueeze(-1)).all()

    save_checkpoint_path = tmp_path / "agent.pt"
    from torchrl_sketch.runs import save_checkpoint

    save_checkpoint(save_checkpoint_path, agent_state(masked))
    assert avoids_revisits(load_agent(save_checkpoint_path))
    assert not avoids_revisits(load_agent(save_checkpoint_path, avoid_revisits=False))
    save_checkpoint(save_checkpoint_path, {"actor": plain.state_dict()})  # a checkpoint from before the mask
    assert not avoids_revisits(load_agent(save_checkpoint_path))


def test_shipped_network_with_the_mask_never_ends_in_a_pen_up_loop(quickdraw_root):
    """On real sketches the pre-trained network alone loops; following the mask it cannot."""
    from pathlib import Path

    from torchrl_sketch.envs import run_episodes
    from torchrl_sketch.models import load_agent

    drawings = [d for c in ("sun", "dog", "bus", "book") for d in load_category(quickdraw_root, c, limit=12)]
    references = build_references(drawings, PAPER_CATEGORIES)
    checkpoint = Path(__file__).resolve().parents[1] / "checkpoints" / "pretrained_qnet.pt"
    env = SketchEnv(references, batch_size=len(references), pixel_strokes=150, total_strokes=150)
    free = run_episodes(env, load_agent(checkpoint, avoid_revisits=False))
    masked = run_episodes(env, load_agent(checkpoint, avoid_revisits=True))
    assert free.pen_up_loop.any(), "these sketches make the unmasked network loop"
    assert not masked.pen_up_loop.any()
    assert masked.similarity[free.pen_up_loop].mean() > free.similarity[free.pen_up_loop].mean()
