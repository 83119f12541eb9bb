"""The agent and the classifier behind the page, loaded once and run on batches of drawings.

A person's drawing is fitted to the canvas exactly like a Quick, Draw! reference
(:func:`torchrl_sketch.data.build_references`), the classifier names its top categories, and the
agent redraws it in one :class:`SketchEnv` episode (:func:`torchrl_sketch.envs.run_episodes`),
one environment per drawing, so a batch of concurrent requests costs one Q-network forward pass per
move instead of one per move and request. The agent moves greedily, or plans its first moves (or
every move) by its own rollouts as evaluation and the robot can
(:func:`torchrl_sketch.training.lookahead.lookahead_policy`): a better drawing for more compute.

:class:`BatchWorker` does the batching: requests that arrive while the worker thread is busy (or
within ``max_wait`` of the first) are run together.
"""

from __future__ import annotations

import asyncio
import base64
import logging
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

import cv2
import numpy as np
import torch

from torchrl_sketch import canvas as cv
from torchrl_sketch.data import Drawing, build_references
from torchrl_sketch.envs import SketchEnv, run_episodes
from torchrl_sketch.models import load_agent, load_classifier
from torchrl_sketch.training.lookahead import lookahead_policy

log = logging.getLogger(__name__)


@dataclass
class Redraw:
    """The agent's redraw of one drawing."""

    waypoints: np.ndarray
    """int64 ``[T + 1, 3]`` rows ``(x, y, pen_down)``, the format of ``waypoints.json``."""
    canvas: np.ndarray
    """uint8 ``[M, M]``: the agent's final canvas (1 = ink)."""
    reference: np.ndarray
    """uint8 ``[M, M]``: the drawing fitted to the canvas, what the agent copied."""
    similarity: float
    mse_similarity: float
    blank_mse_similarity: float
    """``1 - MSE`` an empty canvas scores against the reference: the floor ``mse_similarity`` starts from."""
    guesses: list[dict[str, Any]]
    """The classifier's top categories on the person's drawing."""
    agent_guesses: list[dict[str, Any]]
    """The same on the agent's canvas."""


class Sketcher:
    """The shipped agent and classifier, ready to guess and redraw batches of drawings.

    Not safe to call from several threads at once (the Q-network caches its last input streams):
    :class:`BatchWorker` runs every call on its one thread.
    """

    def __init__(
        self, checkpoint: Path, classifier: Path, max_moves: int, top_k: int, device: str = "cpu", bf16: bool = False,
        canvas_size: int = cv.CANVAS_SIZE, *, lookahead_candidates: int, lookahead_moves: int | None,
    ):
        self.device = torch.device(device)
        self.actor = load_agent(checkpoint, device=self.device, bf16=bf16)
        self.classifier, classifier_checkpoint = load_classifier(classifier, map_location=self.device)
        self.categories: list[str] = list(classifier_checkpoint["categories"])
        self.max_moves = int(max_moves)
        self.top_k = min(int(top_k), len(self.categories))
        self.canvas_size = canvas_size
        self.lookahead_candidates, self.lookahead_moves = int(lookahead_candidates), lookahead_moves

    def references(self, drawings: Sequence[Drawing]):
        """The reference bank of the drawings (packed canvases and start points), fitted like the data's."""
        return build_references(drawings, [drawings[0].category], self.canvas_size)

    @torch.inference_mode()
    def guess(self, canvases: torch.Tensor) -> list[list[dict[str, Any]]]:
        """Top categories ``[{"category", "probability"}, ...]`` of uint8 canvases ``[B, M, M]``."""
        probabilities = self.classifier(canvases.to(self.device).unsqueeze(1).float()).softmax(-1)
        top = probabilities.topk(self.top_k, dim=-1)
        top = top.values.cpu(), top.indices.cpu()
        return [
            [{"category": self.categories[int(i)], "probability": float(p)} for p, i in zip(values, indices)]
            for values, indices in zip(*top)
        ]

    def classify(self, drawings: Sequence[Drawing]) -> list[list[dict[str, Any]]]:
        """The classifier's top categories of each drawing."""
        packed = self.references(drawings)["reference"]
        return self.guess(cv.unpack_canvas(packed, self.canvas_size))

    def redraw(self, drawings: Sequence[Drawing]) -> list[Redraw]:
        """One episode of ``max_moves`` moves per drawing, all in one batched environment: greedy, or with
        ``lookahead_candidates`` K > 1 each move (or each of the first ``lookahead_moves``) the best of
        the agent's top K by its rollouts to the episode's end."""
        references = self.references(drawings)
        env = SketchEnv(
            references, batch_size=len(drawings), device=self.device, pixel_strokes=self.max_moves,
            total_strokes=self.max_moves, seed=0, canvas_size=self.canvas_size,
        )
        episodes = run_episodes(env, lookahead_policy(self.actor, env, self.lookahead_candidates, self.lookahead_moves))
        guesses, agent_guesses = self.guess(episodes.reference), self.guess(episodes.canvas)
        similarity, mse_similarity = episodes.similarity.tolist(), episodes.mse_similarity.tolist()
        blank = episodes.blank_mse_similarity.tolist()
        return [
            Redraw(
                waypoints=episodes.waypoints[i].numpy(), canvas=episodes.canvas[i].numpy(), reference=episodes.reference[i].numpy(),
                similarity=similarity[i], mse_similarity=mse_similarity[i], blank_mse_similarity=blank[i], guesses=guesses[i], agent_guesses=agent_guesses[i],
            )
            for i in range(len(drawings))
        ]


def png_base64(canvas: np.ndarray) -> str:
    """A binary canvas as a base64 PNG, black ink on white, one pixel per canvas pixel."""
    ok, encoded = cv2.imencode(".png", (255 * (1 - canvas)).astype(np.uint8))
    if not ok:
        raise RuntimeError("OpenCV could not encode the canvas as PNG")
    return base64.b64encode(encoded.tobytes()).decode("ascii")


Item = TypeVar("Item")
Result = TypeVar("Result")


class Busy(Exception):
    """Too many requests are already waiting."""


class BatchWorker(Generic[Item, Result]):
    """Runs ``function(items) -> results`` on one worker thread, batching the requests that queue up.

    :meth:`submit` is awaited by each request; a loop task takes the first waiting item and whatever
    arrived while the previous batch ran, then lets more join as long as each comes within ``quiet``
    seconds of the last (a burst of requests is still being parsed), for at most ``max_wait`` seconds,
    up to ``max_batch`` items, and runs them in one call. An exception fails that batch's requests only.
    """

    def __init__(
        self, function: Callable[[list[Item]], list[Result]], max_batch: int, quiet: float, max_wait: float, max_pending: int, name: str
    ):
        self.function, self.max_batch, self.name = function, max_batch, name
        self.quiet, self.max_wait, self.max_pending = quiet, max_wait, max_pending
        self._executor = ThreadPoolExecutor(1, thread_name_prefix=name)
        self._queue: asyncio.Queue[tuple[Item, asyncio.Future]] | None = None
        self._task: asyncio.Task | None = None
        self.batch_sizes: list[int] = []

    def start(self) -> None:
        """Start the loop task on the running event loop."""
        self._queue = asyncio.Queue()
        self._task = asyncio.get_running_loop().create_task(self._loop(), name=self.name)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
        self._executor.shutdown(wait=True, cancel_futures=True)

    def run_now(self, items: list[Item]) -> list[Result]:
        """Run ``items`` on the worker thread and wait (for start-up work such as warming up)."""
        return self._executor.submit(self.function, items).result()

    async def submit(self, item: Item) -> Result:
        if self._queue.qsize() >= self.max_pending:
            raise Busy(f"{self._queue.qsize()} {self.name} requests are already waiting; try again shortly")
        future = asyncio.get_running_loop().create_future()
        self._queue.put_nowait((item, future))
        return await future

    async def _loop(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            batch = [await self._queue.get()]
            deadline = loop.time() + self.max_wait
            while len(batch) < self.max_batch:
                if self._queue.qsize():
                    batch.append(self._queue.get_nowait())
                    continue
                try:
                    batch.append(await asyncio.wait_for(self._queue.get(), min(self.quiet, deadline - loop.time())))
                except TimeoutError:
                    break
            batch = [(item, future) for item, future in batch if not future.done()]  # clients that gave up
            if not batch:
                continue
            self.batch_sizes.append(len(batch))
            start = time.perf_counter()
            try:
                results = await loop.run_in_executor(self._executor, self.function, [item for item, _ in batch])
            except Exception as error:  # reported to each request of the batch
                log.exception("%s batch of %d failed", self.name, len(batch))
                for _, future in batch:
                    if not future.done():
                        future.set_exception(error)
                continue
            log.debug("%s: batch of %d in %.3f s", self.name, len(batch), time.perf_counter() - start)
            for (_, future), result in zip(batch, results):
                if not future.done():
                    future.set_result(result)
