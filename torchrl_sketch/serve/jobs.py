"""Robot jobs: the arm (``jobs.arm``, TEO by default) executes the agent's waypoints in the background, one job at a time.

Each job is one call of :func:`torchrl_sketch.execute.run` (IK, then SAPIEN or kinematics, then the
outputs: video, SVG, end-effector CSV, waypoints JSON...) in a process of its own, started from a
fork server that has already imported the robot stack. A job that raises, crashes the simulator or
runs past ``timeout_s`` is reported failed with its reason; the server process is never touched.
At most ``max_jobs`` jobs are queued or running at once; :meth:`RobotJobs.submit` refuses more.

Each job process leads a process group of its own, so ending a job ends whatever it started too, and
it dies with the fork server (Linux), which itself ends with the server. Stopping the server
(:meth:`RobotJobs.stop`: SIGTERM, Ctrl-C) cancels the queued and running jobs. Every job keeps its
state in ``<job dir>/job.json``.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import queue
import secrets
import signal
import sys
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from multiprocessing import forkserver
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from torchrl_sketch.config import to_container
from torchrl_sketch.runs import record_run, write_json_atomic

log = logging.getLogger(__name__)

STAGE_PROGRESS = {
    "queued": 0.0,
    "starting": 0.05,
    "planning": 0.1,
    "kinematics": 0.25,
    "simulating": 0.25,
    "writing outputs": 0.9,
    "done": 1.0,
}
"""Where the progress bar stands when :func:`torchrl_sketch.execute.run` reports each stage."""

DOWNLOADS = {
    "svg": "strokes.svg", "end_effector_csv": "end_effector_path.csv", "waypoints_json": "waypoints.json",
    "trajectory_json": "trajectory.json",
    "plot_svg": "plot.svg", "plot_hpgl": "plot.hpgl", "plot_gcode": "plot.gcode",  # robot=plotter
}
"""The outputs of ``execute.run`` the page offers for download, by the name it shows (those a job wrote)."""
STOP_JOIN_S = 30.0
"""How long :meth:`RobotJobs.stop` waits for the worker: a job being forked by a fork server still importing the robot stack."""


CANCELLED = "the server was stopped before the robot job finished"


class QueueFull(Exception):
    """``max_jobs`` jobs are already queued or running."""


@dataclass
class Job:
    """One robot execution and what the page needs to follow it."""

    id: str
    directory: Path
    status: str = "queued"
    """``queued`` -> ``running`` -> ``done`` | ``failed`` | ``cancelled`` (the server stopped)."""
    stage: str = "queued"
    progress: float = 0.0
    error: str | None = None
    metrics: dict[str, Any] | None = None
    files: dict[str, Path] = field(default_factory=dict)
    """Finished outputs by file name: the only files the server hands out."""
    config: DictConfig | None = None
    """The composed ``conf/execute.yaml`` of this job (its backend and arm); ``None``: the server's."""
    pid: int | None = None
    submitted: float = field(default_factory=time.time)
    started: float | None = None
    finished: float | None = None

    @property
    def active(self) -> bool:
        return self.status in ("queued", "running")

    def record(self) -> dict[str, Any]:
        """What ``job.json`` holds: the state, and the times as Unix seconds."""
        return {"job": self.id, "status": self.status, "stage": self.stage, "error": self.error, "pid": self.pid,
                "submitted": self.submitted, "started": self.started, "finished": self.finished}

    def describe(self, file_url: str) -> dict[str, Any]:
        """The job as JSON; ``file_url`` is formatted with ``name`` to link each output file."""
        now = self.finished or time.time()
        answer: dict[str, Any] = {
            "job": self.id, "status": self.status, "stage": self.stage, "progress": self.progress,
            "error": self.error, "elapsed_s": round(now - (self.started or now), 2),
        }
        if self.status == "done":
            links = {name: file_url.format(name=name) for name in sorted(self.files)}
            metrics = self.metrics or {}
            video = metrics.get("video")
            animation = metrics.get("gif") or (video if video and video.endswith(".gif") else None)
            executed = sorted(name for name in self.files if name.startswith("executed_") and name != "executed_84.png")
            answer.update(
                metrics=self.metrics,
                files=links,
                video=links.get(video),
                gif=links.get(animation),
                executed_image=links.get(executed[-1]) if executed else None,
                downloads={key: links[name] for key, name in DOWNLOADS.items() if name in links},
            )
        return answer


def execute_job(config: DictConfig, directory: str, connection) -> None:
    """The job process: ``execute.run`` with the job's config, reporting stages and the outcome on ``connection``.

    It first leads a new session (so :func:`kill_job` reaches its own children, such as the video
    encoder, and a terminal's Ctrl-C reaches only the server, which ends the job itself) and, on Linux,
    asks to be killed when the fork server that forked it ends.
    """
    os.setsid()
    if sys.platform == "linux":
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    from torchrl_sketch.execute import run

    try:
        connection.send(("stage", "starting"))
        metrics = run(config, Path(directory), progress=lambda stage: connection.send(("stage", stage)))
        connection.send(("done", metrics))
    except Exception as error:  # noqa: BLE001 - the job's failure is its result
        connection.send(("failed", f"{type(error).__name__}: {error}"))
    finally:
        connection.close()


def kill_job(process: multiprocessing.Process) -> None:
    """SIGKILL the job's process group (the job and all it started); the process alone if it has no group yet."""
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):  # not yet its own group leader, or already gone
        process.kill()


class RobotJobs:
    """A bounded queue of robot jobs and the one thread that runs them in turn.

    ``execute_config`` is the composed ``conf/execute.yaml`` every job starts from; each job writes its
    waypoints into ``jobs_dir/<id>/waypoints.json`` and runs with ``waypoints`` pointing there.
    """

    def __init__(self, execute_config: DictConfig, jobs_dir: Path, max_jobs: int, timeout_s: float, keep: int):
        self.execute_config = execute_config
        self.jobs_dir, self.max_jobs, self.timeout_s, self.keep = Path(jobs_dir), int(max_jobs), float(timeout_s), int(keep)
        self._jobs: OrderedDict[str, Job] = OrderedDict()
        self._lock = threading.Lock()
        self._queue: queue.Queue[Job | None] = queue.Queue()
        self._context = multiprocessing.get_context("forkserver")
        self._context.set_forkserver_preload([__name__, "torchrl_sketch.execute"])
        self._thread = threading.Thread(target=self._work, name="robot-jobs", daemon=True)
        self._stopping = threading.Event()

    def start(self) -> None:
        """Start the worker thread and the fork server (it imports the robot stack while nobody waits)."""
        forkserver.ensure_running()
        self._thread.start()

    def stop(self) -> None:
        """Cancel the queued jobs, end the running one with all it started, and the worker; safe to call again.

        The worker sees the stop within a poll (0.2 s) of its job and kills the job's process group;
        a job still being forked is killed as soon as it exists.
        """
        if not self._stopping.is_set():
            self._stopping.set()
            self._queue.put(None)
        if self._thread.is_alive():
            self._thread.join(timeout=STOP_JOIN_S)

    def submit(self, waypoints: np.ndarray, canvas_size: int, drawing: list, config: DictConfig | None = None) -> Job:
        """Queue a job for ``waypoints`` (rows ``(x, y, pen_down)``), run with ``config`` (default: the
        server's ``execute_config``); raises :class:`QueueFull`."""
        with self._lock:
            active = sum(job.active for job in self._jobs.values())
            if active >= self.max_jobs:
                raise QueueFull(
                    f"the robot is busy: {active} of at most {self.max_jobs} jobs are queued or running; try again when one finishes"
                )
            job_id = secrets.token_hex(6)
            job = Job(id=job_id, directory=self.jobs_dir / f"{time.strftime('%Y%m%d-%H%M%S')}-{job_id}", config=config)
            self._jobs[job.id] = job
            self._forget_old()
        job.directory.mkdir(parents=True)
        write_json_atomic(job.directory / "waypoints.json", {"canvas_size": canvas_size, "waypoints": np.asarray(waypoints).tolist()})
        write_json_atomic(job.directory / "drawing.json", {"drawing": drawing})
        write_json_atomic(job.directory / "job.json", job.record())
        self._queue.put(job)
        return job

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            return self._jobs.get(job_id)

    def _forget_old(self) -> None:
        finished = [job_id for job_id, job in self._jobs.items() if not job.active]
        for job_id in finished[: max(0, len(self._jobs) - self.keep)]:
            del self._jobs[job_id]

    def _work(self) -> None:
        while (job := self._queue.get()) is not None:
            if self._stopping.is_set():
                self._finish(job, error=CANCELLED, status="cancelled")
                continue
            try:
                self._run(job)
            except Exception as error:  # a job never ends the worker
                log.exception("robot job %s", job.id)
                self._finish(job, error=f"{type(error).__name__}: {error}")

    def _run(self, job: Job) -> None:
        config = OmegaConf.merge(job.config or self.execute_config, {"waypoints": str(job.directory / "waypoints.json")})
        record_run(job.directory, to_container(config), seed=int(config.get("seed", 0)))
        job.status, job.started = "running", time.time()
        write_json_atomic(job.directory / "job.json", job.record())
        self._set_stage(job, "starting")
        receiver, sender = self._context.Pipe(duplex=False)
        process = self._context.Process(target=execute_job, args=(config, str(job.directory), sender), name=f"robot-job-{job.id}", daemon=True)
        process.start()
        sender.close()
        job.pid = process.pid
        deadline = time.monotonic() + self.timeout_s
        outcome: tuple = ()
        while not outcome:
            if self._stopping.is_set():
                kill_job(process)
                outcome = ("cancelled", CANCELLED)
            elif time.monotonic() > deadline:
                kill_job(process)
                outcome = ("failed", f"the robot job ran longer than jobs.timeout_s={self.timeout_s:g} s and was stopped")
            elif receiver.poll(0.2):
                try:
                    message = receiver.recv()
                except EOFError:  # the process ended without a word: it crashed
                    process.join(5)
                    outcome = ("failed", f"the robot process ended unexpectedly (exit code {process.exitcode})")
                    continue
                if message[0] == "stage":
                    self._set_stage(job, message[1])
                else:
                    outcome = message
        process.join(10)
        receiver.close()
        if outcome[0] == "done":
            self._finish(job, metrics=outcome[1])
        else:
            self._finish(job, error=outcome[1], status=outcome[0])

    def _set_stage(self, job: Job, stage: str) -> None:
        job.stage = stage
        job.progress = max(job.progress, STAGE_PROGRESS.get(stage, job.progress))
        log.info("robot job %s: %s", job.id, stage)

    def _finish(self, job: Job, metrics: dict | None = None, error: str | None = None, status: str = "failed") -> None:
        if error is None:
            job.files = {path.name: path for path in sorted(job.directory.iterdir()) if path.is_file()}
            job.metrics, job.status, job.stage, job.progress = metrics, "done", "done", 1.0
        else:
            job.error, job.status, job.stage = error, status, status
            log.warning("robot job %s %s: %s", job.id, status, error)
        job.finished = time.time()
        write_json_atomic(job.directory / "job.json", job.record())
