"""precision=auto: bf16 autocast only where the hardware computes bf16 natively."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from torchrl_sketch.config import compose_config
from torchrl_sketch.precision import NATIVE_CPU_BF16_FLAGS, choose_precision, cpu_flags, resolve_precision
from torchrl_sketch.runs import start_run

# Feature flags as /proc/cpuinfo lists them: a Skylake-SP server (AVX-512, no bf16), a Cooper Lake
# (AVX512-BF16) and a Sapphire Rapids (AMX) one.
SKYLAKE = ["fpu", "sse", "sse2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512cd", "avx512bw", "avx512vl"]
COOPER_LAKE = [*SKYLAKE, "avx512_bf16"]
SAPPHIRE_RAPIDS = [*COOPER_LAKE, "amx_bf16", "amx_tile", "amx_int8"]


@pytest.mark.parametrize(("flags", "chosen"), [(SKYLAKE, "fp32"), (COOPER_LAKE, "bf16"), (SAPPHIRE_RAPIDS, "bf16"), ([], "fp32")])
def test_auto_picks_bf16_only_on_a_cpu_with_native_bf16(flags, chosen):
    decision = choose_precision("auto", "cpu", flags, cuda_bf16=False)
    assert decision["requested"] == "auto" and decision["chosen"] == chosen
    if chosen == "fp32":
        assert "emulated" in decision["reason"]


def test_auto_on_cuda_follows_the_device_and_explicit_choices_win():
    assert choose_precision("auto", "cuda", (), cuda_bf16=True)["chosen"] == "bf16"
    assert choose_precision("auto", "cuda", SAPPHIRE_RAPIDS, cuda_bf16=False)["chosen"] == "fp32"
    assert choose_precision("fp32", "cpu", SAPPHIRE_RAPIDS, cuda_bf16=False)["chosen"] == "fp32"
    assert choose_precision("bf16", "cpu", SKYLAKE, cuda_bf16=False) == {"requested": "bf16", "chosen": "bf16",
                                                                         "reason": "set explicitly"}
    with pytest.raises(ValueError, match="precision='fp16'"):
        choose_precision("fp16", "cpu", (), cuda_bf16=False)


def test_this_machine_gets_what_its_cpuinfo_says():
    cpuinfo = Path("/proc/cpuinfo")
    if not cpuinfo.is_file():
        pytest.skip("no /proc/cpuinfo on this system")
    listed = next(line.split(":", 1)[1].split() for line in cpuinfo.read_text().splitlines() if line.startswith("flags"))
    native = bool(set(listed) & set(NATIVE_CPU_BF16_FLAGS))
    assert bool(cpu_flags() & set(NATIVE_CPU_BF16_FLAGS)) == native
    assert resolve_precision("auto", "cpu")["chosen"] == ("bf16" if native else "fp32")


def test_every_experiment_asks_for_auto_and_run_info_records_the_choice(tmp_path):
    for experiment in ("paper", "shipped", "smoke"):
        assert compose_config("train", [f"+experiment={experiment}"]).precision == "auto"
    cfg = compose_config("train", ["+experiment=smoke", "precision=fp32"])
    start_run(cfg, tmp_path)
    recorded = json.loads((tmp_path / "run_info.json").read_text())["precision"]
    assert recorded == {"requested": "fp32", "chosen": "fp32", "reason": "set explicitly"}
    with pytest.raises(Exception, match="precision"):
        compose_config("train", ["precision=fp16"])
