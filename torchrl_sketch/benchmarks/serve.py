"""Latency of the browser app: ``python -m torchrl_sketch.bench serve [--endpoints redraw classify] [--json FILE]``.

Starts the real server (``python -m torchrl_sketch.serve``, its own process, a free loopback port),
then times requests on real Quick, Draw! test sketches from another process. Latency is from sending
the request to the last byte of the answer.

``redraw``: ``POST /api/redraw`` one request at a time, then ``--clients`` requests at once,
``--rounds`` times. Each ``--variants`` entry (space-separated overrides of ``conf/serve.yaml``)
repeats the concurrent rounds on a server started with it, so that its effect is a ratio measured on
the same machine in the same run: by default one drawing per episode (``batching.redraw.max_batch=1``, what
batching gains) and the Q-network in bfloat16 (``bf16=true``).

``classify``: ``POST /api/classify``, the page's live guesses, from each of ``--classify-clients``
(default 1 and 16) clients that send ``--classify-requests`` requests each, one after another, all
clients at the same time (a page asks again as soon as its last guess came back).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import httpx
import numpy as np

from torchrl_sketch.data import PAPER_CATEGORIES, first_test_drawings
from torchrl_sketch.runs import REPO_ROOT


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m torchrl_sketch.bench serve", description=__doc__)
    p.add_argument("--clients", type=int, default=16, help="redraw requests sent at once per round")
    p.add_argument("--rounds", type=int, default=5, help="concurrent rounds timed")
    p.add_argument("--sequential", type=int, default=16, help="single requests timed one after another")
    p.add_argument("--variants", nargs="*", default=["batching.redraw.max_batch=1", "bf16=true"],
                   help="server variants for the concurrent rounds, each a space-separated list of overrides")
    p.add_argument("--overrides", nargs="*", default=[], help="overrides of conf/serve.yaml for every server")
    p.add_argument("--endpoints", nargs="+", choices=("redraw", "classify"), default=["redraw", "classify"],
                   help="which requests to time")
    p.add_argument("--classify-clients", type=int, nargs="+", default=[1, 16],
                   help="numbers of clients asking for guesses at the same time")
    p.add_argument("--classify-requests", type=int, default=20, help="classify requests per client")
    return p


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@contextmanager
def running_server(overrides: list[str]):
    """``python -m torchrl_sketch.serve`` with ``overrides``; yields ``(base URL, seconds until it answered)``."""
    with tempfile.TemporaryDirectory(prefix="serve_bench_") as run_dir:
        port = _free_port()
        command = [sys.executable, "-m", "torchrl_sketch.serve", f"port={port}", f"hydra.run.dir={run_dir}", "jobs.robot=kinematic", *overrides]
        log_path = Path(run_dir) / "server.log"
        with log_path.open("w") as log:
            start = time.perf_counter()
            process = subprocess.Popen(command, cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT)
            url = f"http://127.0.0.1:{port}"
            try:
                while True:
                    if process.poll() is not None:
                        raise RuntimeError(f"the server exited with {process.returncode}:\n{log_path.read_text()}")
                    try:
                        httpx.get(f"{url}/api/info", timeout=2).raise_for_status()
                        break
                    except httpx.HTTPError:
                        time.sleep(0.1)
                yield url, time.perf_counter() - start
            finally:
                process.terminate()
                process.wait(timeout=30)


def _bodies(count: int) -> list[bytes]:
    """``count`` test sketches as request bodies (encoded once, outside the timing), cycling over the 13 categories."""
    categories = len(PAPER_CATEGORIES)
    per_category = -(-count // categories)
    by_category = first_test_drawings(None, PAPER_CATEGORIES, per_category)  # category after category
    drawings = [by_category[(k % categories) * per_category + k // categories] for k in range(count)]
    return [json.dumps({"drawing": [[s[:, 0].tolist(), s[:, 1].tolist()] for s in d.strokes]}).encode() for d in drawings]


async def _timed(client: httpx.AsyncClient, body: bytes, endpoint: str = "redraw") -> float:
    start = time.perf_counter()
    response = await client.post(f"/api/{endpoint}", content=body, headers={"Content-Type": "application/json"})
    response.raise_for_status()
    response.json()
    return time.perf_counter() - start


async def _concurrent_rounds(url: str, bodies: list[bytes], rounds: int) -> tuple[list[float], list[float]]:
    # A connection per request: the server closes connections idle for 5 s, as some are between rounds.
    limits = httpx.Limits(max_connections=len(bodies), max_keepalive_connections=0)
    async with httpx.AsyncClient(base_url=url, timeout=300, limits=limits) as client:
        await asyncio.gather(*(_timed(client, body) for body in bodies))  # first-call costs of the server
        latencies, walls = [], []
        for _ in range(rounds):
            start = time.perf_counter()
            latencies += await asyncio.gather(*(_timed(client, body) for body in bodies))
            walls.append(time.perf_counter() - start)
    return latencies, walls


async def _sequential(url: str, bodies: list[bytes]) -> list[float]:
    async with httpx.AsyncClient(base_url=url, timeout=300) as client:
        await _timed(client, bodies[0])
        return [await _timed(client, body) for body in bodies]


async def _classify_clients(url: str, bodies: list[bytes], clients: int, per_client: int) -> tuple[list[float], list[float]]:
    """``clients`` closed-loop clients, each with its own connection, ``per_client`` guesses each."""
    async def one_client(offset: int) -> list[float]:
        async with httpx.AsyncClient(base_url=url, timeout=60) as client:
            await _timed(client, bodies[offset % len(bodies)], "classify")  # connection set-up
            return [await _timed(client, bodies[(offset + k) % len(bodies)], "classify") for k in range(per_client)]

    start = time.perf_counter()
    per_client_latencies = await asyncio.gather(*(one_client(index * per_client) for index in range(clients)))
    return [latency for latencies in per_client_latencies for latency in latencies], [time.perf_counter() - start]


def _summary(latencies: list[float], walls: list[float] | None = None) -> dict:
    values = np.asarray(latencies)
    figures = {"requests": len(values), "p50_s": float(np.percentile(values, 50)), "p95_s": float(np.percentile(values, 95)),
               "max_s": float(values.max())}
    if walls:
        figures["redraws_per_s"] = len(values) / float(np.sum(walls))
    return figures


def run(args) -> dict:
    figures: dict = {}
    if "redraw" in args.endpoints:
        figures.update(run_redraw(args))
    if "classify" in args.endpoints:
        figures["classify"] = run_classify(args)
    return {"serve": figures}


def run_classify(args) -> dict:
    """p50 / p95 of ``POST /api/classify`` for each number of simultaneous clients."""
    bodies = _bodies(64)  # cycled: what is timed is the request, not which sketch
    figures: dict = {"requests_per_client": args.classify_requests, "clients": {}}
    with running_server(args.overrides) as (url, _):
        info = httpx.get(f"{url}/api/info").json()
        figures["categories"] = len(info["categories"])
        for clients in args.classify_clients:
            timed = _summary(*asyncio.run(_classify_clients(url, bodies, clients, args.classify_requests)))
            figures["clients"][str(clients)] = {**timed, "guesses_per_s": timed.pop("redraws_per_s")}
    print(f"POST /api/classify, {figures['categories']} categories, {args.classify_requests} requests per client")
    print(f"{'clients':>8} {'requests':>8} {'p50':>8} {'p95':>8} {'max':>8} {'guesses/s':>10}")
    for clients, f in figures["clients"].items():
        print(f"{clients:>8} {f['requests']:>8} {1e3 * f['p50_s']:>6.1f}ms {1e3 * f['p95_s']:>6.1f}ms "
              f"{1e3 * f['max_s']:>6.1f}ms {f['guesses_per_s']:>10.1f}")
    return figures


def run_redraw(args) -> dict:
    """p50 / p95 of ``POST /api/redraw``, one at a time and ``--clients`` at once, per server variant."""
    bodies = _bodies(max(args.clients, args.sequential))
    figures: dict = {"clients": args.clients, "rounds": args.rounds, "variants": {}}
    with running_server(args.overrides) as (url, startup_s):
        figures["startup_s"] = startup_s
        figures["sequential"] = _summary(asyncio.run(_sequential(url, bodies[: args.sequential])))
        figures["concurrent"] = _summary(*asyncio.run(_concurrent_rounds(url, bodies[: args.clients], args.rounds)))
    for variant in args.variants:
        with running_server([*args.overrides, *variant.split()]) as (url, _):
            timed = _summary(*asyncio.run(_concurrent_rounds(url, bodies[: args.clients], args.rounds)))
        timed["p50_vs_default"] = timed["p50_s"] / figures["concurrent"]["p50_s"]
        figures["variants"][variant] = timed

    print(f"server start-up (command to first answer): {figures['startup_s']:.1f} s")
    print(f"{'POST /api/redraw':<44} {'requests':>8} {'p50':>8} {'p95':>8} {'max':>8} {'redraws/s':>10}")
    rows = [("one at a time", figures["sequential"]), (f"{args.clients} at once", figures["concurrent"])]
    rows += [(f"{args.clients} at once, {variant}", timed) for variant, timed in figures["variants"].items()]
    for label, f in rows:
        rate = f"{f['redraws_per_s']:10.2f}" if "redraws_per_s" in f else f"{'':>10}"
        ratio = f"   p50 x{f['p50_vs_default']:.2f} of the default" if "p50_vs_default" in f else ""
        print(f"{label:<44} {f['requests']:>8} {f['p50_s']:>7.3f}s {f['p95_s']:>7.3f}s {f['max_s']:>7.3f}s {rate}{ratio}")
    return figures
