"""``python -m torchrl_sketch.serve [port=8000] [host=127.0.0.1] [jobs.robot=kinematic] ...`` (conf/serve.yaml)."""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import uvicorn
from omegaconf import DictConfig

import torchrl_sketch.config  # noqa: F401  (registers the config schemas)
from torchrl_sketch.runs import start_run
from torchrl_sketch.serve.app import create_app

log = logging.getLogger(__name__)


@hydra.main(config_path="../../conf", config_name="serve", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    run_dir = start_run(cfg, Path(HydraConfig.get().runtime.output_dir))
    app = create_app(cfg, run_dir)
    log.info("open http://%s:%d/ in a browser (robot jobs write into %s)", cfg.host, cfg.port, run_dir / "jobs")
    try:
        uvicorn.run(app, host=cfg.host, port=cfg.port, log_config=None)
    finally:  # the app's shutdown stops the robot jobs; a second Ctrl-C skips it, so stop them here too
        app.state.jobs.stop()


if __name__ == "__main__":
    main()
