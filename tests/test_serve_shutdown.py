"""Stopping ``python -m torchrl_sketch.serve`` (SIGTERM, or Ctrl-C's SIGINT) while TEO draws leaves nothing running.

The server is the real command in its own process on a loopback port; the robot job is a real SAPIEN
simulation slowed down to run for minutes, and a second job waits behind it. After the signal, every process the server had
started (the fork server, the job, anything they started) must be gone within a generous deadline,
and the job's record on disk must say it was cancelled.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import httpx
import psutil
import pytest
from test_serve_browser import REPO_ROOT, free_port

LINE = {"drawing": [[[0, 30, 60, 90], [0, 40, 0, 40]]]}
# No camera, and a marker slowed to mm/s: a job simulates for minutes, far beyond the deadline below.
SLOW_JOB = '["robot.sim.render=off","robot.trajectory.draw_speed=0.001","robot.trajectory.travel_speed=0.002"]'
MARK = "TORCHRL_SKETCH_SHUTDOWN_TEST"  # an environment variable every process of the server inherits
DEADLINE_S = 30  # generous: the point is that nothing is left, not how fast it goes
START_S = 600  # bounded waits for the server and the job to get going (a busy machine imports slowly)


def start_server(run_dir: Path, token: str) -> tuple[subprocess.Popen, str]:
    """The one-command server with robot jobs in SAPIEN; ``token`` in its environment marks all it starts."""
    port = free_port()
    command = [sys.executable, "-m", "torchrl_sketch.serve", f"port={port}", f"hydra.run.dir={run_dir}",
               "jobs.robot=sapien", f"jobs.overrides={SLOW_JOB}"]
    log = (run_dir / "server.log").open("w")
    process = subprocess.Popen(command, cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT, env=os.environ | {MARK: token})
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + START_S
    while True:
        assert process.poll() is None, f"the server exited with {process.returncode}:\n{(run_dir / 'server.log').read_text()}"
        try:
            httpx.get(f"{url}/api/info", timeout=2).raise_for_status()
            return process, url
        except httpx.HTTPError:
            if time.monotonic() > deadline:
                process.kill()
                raise AssertionError(f"no answer from {url} after {START_S} s:\n{(run_dir / 'server.log').read_text()}") from None
            time.sleep(0.3)


def marked_processes(token: str) -> list[psutil.Process]:
    """Every process with ``token`` in its environment: the server's descendants, re-parented or not."""
    found = []
    for process in psutil.process_iter():
        try:
            if process.environ().get(MARK) == token:
                found.append(process)
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
    return found


def wait_for_stage(url: str, job: str, stage: str, timeout: float = START_S) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = httpx.get(f"{url}/api/jobs/{job}", timeout=10).json()
        if status["stage"] == stage or status["status"] in ("done", "failed"):
            return status
        time.sleep(0.1)
    raise AssertionError(f"robot job {job} did not reach {stage!r} in {timeout} s")


@pytest.mark.parametrize("signal_number, stage", [(signal.SIGTERM, "simulating"), (signal.SIGINT, "starting")],
                         ids=["SIGTERM-while-simulating", "SIGINT-while-the-job-starts"])
def test_a_stop_signal_while_robot_jobs_run_ends_every_process_and_cancels_the_jobs(tmp_path, signal_number, stage):
    token = uuid.uuid4().hex
    server, url = start_server(tmp_path, token)
    try:
        running = httpx.post(f"{url}/api/execute", json=LINE, timeout=60).json()["job"]
        queued = httpx.post(f"{url}/api/execute", json=LINE, timeout=60).json()["job"]
        assert wait_for_stage(url, running, stage)["stage"] == stage
        assert len(marked_processes(token)) >= 2  # the server and its fork server at least
        server.send_signal(signal_number)
        signalled = time.monotonic()
        server.wait(timeout=DEADLINE_S)
        while (left := marked_processes(token)) and time.monotonic() < signalled + DEADLINE_S:
            time.sleep(0.2)
        assert not left, f"still running {DEADLINE_S} s after {signal_number.name}: {[(p.pid, p.cmdline()[:4]) for p in left]}"
        print(f"{signal_number.name}: no process left {time.monotonic() - signalled:.1f} s after the signal")
    finally:
        for process in marked_processes(token):
            process.kill()
    log = (tmp_path / "server.log").read_text()
    for job in (running, queued):
        record = json.loads(next((tmp_path / "jobs").glob(f"*-{job}/job.json")).read_text())
        assert record["status"] == "cancelled", (record, log[-3000:])
        assert record["error"] == "the server was stopped before the robot job finished"
        assert f"robot job {job} cancelled" in log
