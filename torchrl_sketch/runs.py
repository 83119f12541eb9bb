"""Run bookkeeping shared by every entry point: provenance, seeding, atomic checkpoints.

Each run directory records what produced it (``run_info.json``: resolved config, seed, package
versions, git commit) so that a figure can always be traced back and reproduced, and checkpoints are
written atomically so that a killed run resumes from its last *complete* checkpoint.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import random
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

REPO_ROOT = Path(__file__).resolve().parents[1]


def repo_path(value: str | Path) -> Path:
    """A path of the project's own files (checkpoints, URDFs): relative paths are relative to the
    repository root, not the working directory."""
    path = Path(value)
    return path if path.is_absolute() else REPO_ROOT / path


PACKAGES = ("torch", "torchrl", "tensordict", "numpy", "gymnasium", "hydra-core", "opencv-python-headless",
            "opencv-python", "sapien", "pytorch-kinematics")


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and torch; environments and collectors take their own seeds as well."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def git_commit() -> dict[str, Any]:
    """The commit the code runs from and whether the working tree had uncommitted changes."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True, check=True).stdout.strip()

    try:
        return {"commit": git("rev-parse", "HEAD"), "dirty": bool(git("status", "--porcelain", "--untracked-files=no"))}
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}


def package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def cpuinfo_field(name: str) -> str | None:
    """The first ``name`` line's value in ``/proc/cpuinfo`` (``"model name"``, ``"flags"``), or ``None``
    where there is no such file or line (not Linux)."""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith(name):
                return line.split(":", 1)[1].strip()
    return None


def machine() -> dict[str, Any]:
    """The CPU model and core count: speed figures from a run only compare on the same machine."""
    return {"cpu": cpuinfo_field("model name") or platform.processor() or None, "cores": os.cpu_count()}


def start_run(cfg, run_dir: Path) -> Path:
    """What every entry point does first: check the composed config, set threads and seeds, record the run.

    The check (:func:`torchrl_sketch.config.validate`) comes before anything is loaded, so a bad
    override fails at once with the key, the value and what is allowed.
    """
    from torchrl_sketch.config import to_container, validate
    from torchrl_sketch.precision import config_precision

    validate(cfg)
    torch.set_num_threads(int(cfg.threads))
    seed_everything(int(cfg.seed))
    precision = config_precision(cfg) if "precision" in cfg else None
    record_run(Path(run_dir), to_container(cfg), int(cfg.seed), precision)
    if precision is not None:
        print(f"precision: {precision['chosen']} ({precision['reason']})")
    return Path(run_dir)


def record_run(run_dir: Path, config: dict[str, Any], seed: int, precision: dict[str, str] | None = None) -> dict[str, Any]:
    """Write ``run_info.json`` (config, seed, versions, commit, command line, machine, precision) into ``run_dir``.

    A run directory used again (``resume=true``) keeps what produced its earlier parts: the info
    already there moves, newest first, into the ``"earlier"`` list of the new one.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / "run_info.json"
    earlier = []
    if path.is_file():
        previous = json.loads(path.read_text())
        earlier = [{key: value for key, value in previous.items() if key != "earlier"}, *previous.get("earlier", [])]
    info = {
        "seed": seed,
        "command": sys.argv,
        "versions": package_versions(),
        "git": git_commit(),
        "machine": machine(),
        "torch_threads": torch.get_num_threads(),
        "precision": precision,
        "config": config,
        "earlier": earlier,
    }
    write_json_atomic(path, info)
    return info


def record_stage_seconds(run_dir: Path, stage: str, seconds: float) -> None:
    """Add one stage's wall time to ``run_info.json`` (``stage_seconds``), so what a recipe costs on
    this machine is on record beside its config; a resumed run's earlier times stay in ``"earlier"``."""
    path = Path(run_dir) / "run_info.json"
    info = json.loads(path.read_text())
    info.setdefault("stage_seconds", {})[stage] = round(seconds, 1)
    write_json_atomic(path, info)


def write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str))
    os.replace(tmp, path)


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """``torch.save`` to a temporary file, then rename: a reader never sees a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """A checkpoint of this project: tensors, numbers, strings and containers only (``weights_only``),
    so loading a file from elsewhere cannot run its code."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    return torch.load(path, map_location=map_location, weights_only=True)
