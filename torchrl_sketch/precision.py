"""Which number format the networks train in: ``precision=auto|fp32|bf16`` (top level of every config).

bfloat16 autocast halves the memory traffic of the Q-network's convolutions, but only hardware with
native bf16 arithmetic gains from it: a CPU with AVX512-BF16 or AMX runs a Double-DQN update about
2x faster than fp32, a CPU without them emulates bf16 and runs it about 2.5x slower. ``auto`` picks
bf16 exactly where it is native (a CUDA device that supports it; a CPU with ``avx512_bf16`` or
``amx_bf16``) and fp32 elsewhere; ``fp32`` and ``bf16`` force the choice. ``run_info.json`` records
``precision: {requested, chosen, reason}``.
"""

from __future__ import annotations

from collections.abc import Iterable
from functools import cache

import torch

from torchrl_sketch.runs import cpuinfo_field

PRECISIONS = ("auto", "fp32", "bf16")
NATIVE_CPU_BF16_FLAGS = ("avx512_bf16", "amx_bf16")


def choose_precision(requested: str, device_type: str, cpu_flags: Iterable[str], cuda_bf16: bool) -> dict[str, str]:
    """``{"requested", "chosen", "reason"}`` for a device and what its hardware offers.

    ``cpu_flags`` are the CPU's feature flags as ``/proc/cpuinfo`` names them; ``cuda_bf16`` whether
    the CUDA device supports bf16. Pure, so it can be checked on capability strings of any machine.
    """
    if requested not in PRECISIONS:
        raise ValueError(f"precision={requested!r}: expected one of {', '.join(PRECISIONS)}")
    if requested != "auto":
        return {"requested": requested, "chosen": requested, "reason": "set explicitly"}
    if device_type == "cuda":
        chosen = "bf16" if cuda_bf16 else "fp32"
        reason = "the CUDA device supports bf16" if cuda_bf16 else "the CUDA device has no bf16 support"
        return {"requested": requested, "chosen": chosen, "reason": reason}
    native = sorted(set(cpu_flags) & set(NATIVE_CPU_BF16_FLAGS))
    if native:
        return {"requested": requested, "chosen": "bf16", "reason": f"the CPU has native bf16 ({', '.join(native)})"}
    return {"requested": requested, "chosen": "fp32",
            "reason": f"the CPU has none of {', '.join(NATIVE_CPU_BF16_FLAGS)}: bf16 would be emulated, slower than fp32"}


@cache
def cpu_flags() -> frozenset[str]:
    """This CPU's bf16-relevant feature flags: torch's own probes, else ``/proc/cpuinfo``."""
    probes = {"avx512_bf16": getattr(torch.cpu, "_is_avx512_bf16_supported", None),
              "amx_bf16": getattr(torch.cpu, "_is_amx_tile_supported", None)}
    if all(probe is not None for probe in probes.values()):
        return frozenset(flag for flag, probe in probes.items() if probe())
    return frozenset((cpuinfo_field("flags") or "").split())


def resolve_precision(requested: str, device: str | torch.device) -> dict[str, str]:
    """:func:`choose_precision` for this machine and ``device``."""
    device = torch.device(device)
    cuda_bf16 = device.type == "cuda" and torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return choose_precision(str(requested), device.type, cpu_flags() if device.type == "cpu" else (), cuda_bf16)


def config_precision(cfg) -> dict[str, str]:
    """:func:`resolve_precision` of a composed config's ``precision`` and ``device``."""
    return resolve_precision(str(getattr(cfg.precision, "value", cfg.precision)), str(cfg.device))


def use_bf16(cfg) -> bool:
    """Whether a composed config's networks run under bf16 autocast."""
    return config_precision(cfg)["chosen"] == "bf16"
