"""The JSON API of the browser app, over HTTP on loopback: the real agent, classifier, TEO and data."""

from __future__ import annotations

import base64
import json
import os
import re
import signal
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import httpx
import numpy as np
import pytest
import torch
from fastapi import FastAPI
from hydra.errors import ConfigCompositionException

from torchrl_sketch import canvas as cv
from torchrl_sketch.config import ConfigError, compose_config
from torchrl_sketch.data import available_categories, category_file, load_category, rasterize, split_drawings
from torchrl_sketch.execute import agent_waypoints, commanded_canvas
from torchrl_sketch.models import load_classifier
from torchrl_sketch.runs import repo_path
from torchrl_sketch.serve import create_app, serve_in_background

torch.set_num_threads(1)
LINE = {"drawing": [[[0, 30, 60], [0, 40, 0]]]}


@dataclass
class Server:
    client: httpx.Client
    app: FastAPI


def drawing_json(drawing) -> dict:
    """A Quick, Draw! drawing in the API's stroke form ``[[x...], [y...]]``."""
    return {"drawing": [[stroke[:, 0].tolist(), stroke[:, 1].tolist()] for stroke in drawing.strokes]}


def decode_png(text: str) -> np.ndarray:
    """A canvas PNG of the API as a binary ``[M, M]`` canvas (1 = ink)."""
    image = cv2.imdecode(np.frombuffer(base64.b64decode(text), np.uint8), cv2.IMREAD_GRAYSCALE)
    return (image < 128).astype(np.uint8)


def wait_for_job(client: httpx.Client, job_id: str, until=("done", "failed"), timeout: float = 180.0) -> dict:
    deadline = time.monotonic() + timeout
    status = {}
    while time.monotonic() < deadline:
        status = client.get(f"/api/jobs/{job_id}").json()
        if status["status"] in until or status["stage"] in until:
            return status
        time.sleep(0.1)
    raise AssertionError(f"robot job {job_id} not {until} after {timeout} s: {status}")


def serve(tmp_path_factory, *overrides: str):
    """A server for ``conf/serve.yaml`` with ``overrides`` (robot jobs: IK only unless overridden)."""
    app = create_app(compose_config("serve", ["jobs.robot=kinematic", *overrides]), tmp_path_factory.mktemp("serve"))
    return app, serve_in_background(app)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    app, running = serve(tmp_path_factory, "jobs.max_jobs=2")
    with running as url, httpx.Client(base_url=url, timeout=120) as client:
        yield Server(client, app)


@pytest.fixture(scope="module")
def flower():
    return load_category(None, "flower", limit=1)[0]


# ----------------------------------------------------------------------------------------- config
def test_a_bad_serve_override_fails_when_the_config_is_composed():
    with pytest.raises(ConfigCompositionException) as error:
        compose_config("serve", ["port=abc"])
    assert "port" in str(error.value.__cause__) and "abc" in str(error.value.__cause__)
    with pytest.raises(ConfigError) as error:
        compose_config("serve", ["port=70000", "jobs.robot=arm", "jobs.arm=ur5", "limits.max_points=0", "batching.redraw.max_wait_ms=-1",
                                 "lookahead_candidates=0"])
    for line in ("port=70000: expected a TCP port in [0, 65535]", "lookahead_candidates=0: expected a number > 0", "jobs.robot='arm': expected one of the robot configs in conf/robot: kinematic, plotter, sapien",
                 "jobs.arm='ur5': expected one of the arm configs in conf/arm: panda, teo, xarm_lite6",
                 "limits.max_points=0: expected a number > 0", "batching.redraw.max_wait_ms=-1.0: expected a number >= 0"):
        assert line in str(error.value)


# ------------------------------------------------------------------------------- redraw, guesses
def test_redraw_answers_the_agents_waypoints_canvas_and_scores(server, flower):
    answer = server.client.post("/api/redraw", json=drawing_json(flower)).json()
    waypoints = np.asarray(answer["waypoints"])
    reference, canvas = decode_png(answer["reference_png"]), decode_png(answer["canvas_png"])
    assert waypoints.shape == (151, 3) and answer["canvas_size"] == cv.CANVAS_SIZE
    assert np.array_equal(reference, rasterize(flower))  # fitted to the canvas exactly like a reference
    assert waypoints[0].tolist() == [*cv.fit_to_canvas(flower.strokes)[0][0].tolist(), 0]
    assert np.abs(np.diff(waypoints[:, :2], axis=0)).max() <= cv.MAX_STEP
    assert np.array_equal(canvas, commanded_canvas(waypoints, cv.CANVAS_SIZE))  # the canvas is what the waypoints draw
    canvas_t, reference_t = torch.from_numpy(canvas), torch.from_numpy(reference)
    assert answer["similarity"] == pytest.approx(float(cv.similarity(canvas_t, reference_t)), abs=1e-6)
    assert answer["mse_similarity"] == pytest.approx(float(cv.mse_similarity(canvas_t, reference_t)), abs=1e-6)
    assert answer["similarity"] > 0.2 and canvas.sum() > 100  # the agent drew, mostly on the sketch
    assert answer["guesses"][0]["category"] == "flower"
    assert len(answer["agent_guesses"]) == 3


def test_a_quick_draw_ndjson_line_is_a_valid_request(server):
    with category_file(None, "sun").open() as file:
        line = file.readline()
    assert set(json.loads(line)) > {"drawing"}  # word, key_id, countrycode, ... are ignored
    response = server.client.post("/api/redraw", content=line, headers={"Content-Type": "application/json"})
    assert response.status_code == 200 and response.json()["guesses"][0]["category"] == "sun"


def test_any_coordinate_range_is_fitted_to_the_same_redraw(server, flower):
    original = server.client.post("/api/redraw", json=drawing_json(flower)).json()
    moved = {"drawing": [[[10 * x - 5000 for x in xs], [10 * y + 0.5 for y in ys]] for xs, ys in drawing_json(flower)["drawing"]]}
    answer = server.client.post("/api/redraw", json=moved).json()
    assert answer["waypoints"] == original["waypoints"] and answer["similarity"] == original["similarity"]


EVERYDAY = ("cat", "house", "tree", "car", "fish", "apple", "bicycle", "clock", "cup", "chair")


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_info_lists_every_category_the_classifier_knows(server):
    info = server.client.get("/api/info").json()
    assert info["categories"] == available_categories(None) and len(info["categories"]) == 345
    assert info["categories"] == server.app.state.sketcher.categories


@pytest.mark.usefixtures("quickdraw_root")  # the default data root must hold the development data
def test_guesses_name_what_was_drawn(server):
    """Held-out sketches (the classifier's test split) of ten everyday categories, three each."""
    held_out = load_classifier(repo_path(compose_config("serve").classifier.checkpoint))[1]["config"]["classifier"]["test_fraction"]
    named, asked = 0, 0
    for category in EVERYDAY:
        for drawing in split_drawings(load_category(None, category), "test", held_out)[:3]:
            guesses = server.client.post("/api/classify", json=drawing_json(drawing)).json()["guesses"]
            probabilities = [g["probability"] for g in guesses]
            assert len(guesses) == 3 and probabilities == sorted(probabilities, reverse=True) and sum(probabilities) <= 1 + 1e-6
            named += category in [g["category"] for g in guesses]
            asked += 1
    assert named >= 0.7 * asked, f"the true category was among the 3 guesses for only {named} of {asked} test sketches"


def test_a_planning_server_redraws_as_the_robot_plans_and_says_so(tmp_path_factory, server, flower):
    planning = ["lookahead_candidates=8", "lookahead_moves=1"]  # the first move, the best of the top 8 by rollouts
    _, running = serve(tmp_path_factory, *planning)
    with running as url, httpx.Client(base_url=url, timeout=120) as client:
        info = client.get("/api/info").json()
        planned = client.post("/api/redraw", json=drawing_json(flower)).json()
    greedy = server.client.post("/api/redraw", json=drawing_json(flower)).json()
    assert info["lookahead"] == {"candidates": 8, "moves": 1}
    assert server.client.get("/api/info").json()["lookahead"] == {"candidates": 1, "moves": None}
    _, greedy_with_moves = serve(tmp_path_factory, "lookahead_moves=3")  # K = 1 plans nothing: moves null
    with greedy_with_moves as url:
        assert httpx.get(f"{url}/api/info", timeout=60).json()["lookahead"] == {"candidates": 1, "moves": None}
    assert planned["waypoints"] == agent_waypoints(flower, compose_config("execute", planning)).tolist()
    assert greedy["waypoints"] == agent_waypoints(flower, compose_config("execute")).tolist()
    assert planned["waypoints"][:2] != greedy["waypoints"][:2]  # the planner chose another first move here


def test_concurrent_redraws_are_batched_and_each_gets_its_own_answer(server):
    drawings = [d for category in ("hammer", "sun", "bus", "whale") for d in load_category(None, category, limit=4)]
    alone = [server.client.post("/api/redraw", json=drawing_json(d)).json() for d in drawings[:3]]
    batches_before = len(server.app.state.redraws.batch_sizes)
    with ThreadPoolExecutor(len(drawings)) as pool:
        responses = list(pool.map(lambda d: server.client.post("/api/redraw", json=drawing_json(d)), drawings))
    assert [r.status_code for r in responses] == [200] * 16
    answers = [r.json() for r in responses]
    for answer, drawing in zip(answers, drawings):
        assert np.array_equal(decode_png(answer["reference_png"]), rasterize(drawing))
    for answer, single in zip(answers, alone):  # batching does not change what the agent draws
        assert answer["waypoints"] == single["waypoints"] and answer["similarity"] == pytest.approx(single["similarity"])
    batch_sizes = server.app.state.redraws.batch_sizes[batches_before:]
    assert sum(batch_sizes) == 16 and max(batch_sizes) > 1


# ------------------------------------------------------------------------------------ bad input
def stroke_list(count: int, points: int) -> dict:
    return {"drawing": [[list(range(points)), list(range(points))] for _ in range(count)]}


BAD_BODIES = {
    "malformed JSON": ('{"drawing": [[[1, 2], [3', 400, "malformed JSON"),
    "not an object": ("[1, 2]", 422, "body: Input should be an object"),
    "no drawing key": ('{"strokes": []}', 422, "drawing: Field required"),
    "drawing not a list": ('{"drawing": "a cat"}', 422, "drawing: Input should be a valid array (got 'a cat')"),
    "unequal x/y lengths": ('{"drawing": [[[1, 2, 3], [4, 5]]]}', 422, "stroke 0 has 3 x values but 2 y values"),
    "string coordinate": ('{"drawing": [[[1, 2], [3, 4]], [[1, "a"], [3, 4]]]}', 422, "stroke 1, x[1]: Input should be a valid number (got 'a')"),
    "boolean coordinate": ('{"drawing": [[[1, 2], [3, true]]]}', 422, "stroke 0, y[1]: Input should be a valid number"),
    "NaN": ('{"drawing": [[[1, NaN], [3, 4]]]}', 422, "stroke 0, x[1]: Input should be a finite number"),
    "infinity": ('{"drawing": [[[1, 2], [3, -Infinity]]]}', 422, "stroke 0, y[1]: Input should be a finite number"),
    "overflowing number": ('{"drawing": [[[1, 1e400], [3, 4]]]}', 422, "stroke 0, x[1]: Input should be a finite number"),
    "no strokes": ('{"drawing": []}', 422, "the drawing has no strokes"),
    "empty stroke": ('{"drawing": [[[], []]]}', 422, "stroke 0 has no points"),
    "stroke not a pair of lists": ('{"drawing": [[1, 2]]}', 422, "stroke 0, x: Input should be a valid array"),
    "too many strokes": (stroke_list(201, 2), 422, "the drawing has 201 strokes; at most 200 are accepted"),
    "too many points": (stroke_list(11, 500), 422, "the drawing has 5500 points; at most 5000 are accepted"),
    "huge coordinate": ('{"drawing": [[[1, 2e7], [3, 4]]]}', 422, "stroke 0 has a coordinate of magnitude 2e+07; at most 1e+06"),
    "oversized body": ('{"drawing": [[[' + "1," * 150_000 + "1], [1]]]}", 413, "larger than 262144 bytes"),
}


@pytest.mark.parametrize("endpoint", ["/api/redraw", "/api/classify", "/api/execute"])
@pytest.mark.parametrize("case", list(BAD_BODIES))
def test_bad_input_gets_a_4xx_json_error_saying_what_is_wrong(server, endpoint, case):
    body, status, message = BAD_BODIES[case]
    content = body if isinstance(body, str) else httpx.Request("POST", "/", json=body).content
    response = server.client.post(endpoint, content=content, headers={"Content-Type": "application/json"})
    assert response.status_code == status, response.text
    assert message in response.json()["error"]


def test_oversized_body_without_length_is_cut_off_and_the_server_keeps_serving(server):
    chunks = (b'{"drawing": [[[' + b"1," * 10_000 for _ in range(40))  # 800 kB, chunked: no Content-Length
    response = server.client.post("/api/redraw", content=chunks, headers={"Content-Type": "application/json"})
    assert response.status_code == 413 and "larger than 262144 bytes" in response.json()["error"]
    assert server.client.post("/api/redraw", json=LINE).status_code == 200


def test_unknown_routes_jobs_and_job_files_are_json_404s(server):
    assert server.client.get("/api/nothing").json() == {"error": "Not Found"}
    assert server.client.get("/api/redraw").status_code == 405
    missing = server.client.get("/api/jobs/0123456789ab")
    assert missing.status_code == 404 and "no robot job '0123456789ab'" in missing.json()["error"]


def test_the_server_keeps_serving_after_every_bad_input(server):
    for body, _, _ in BAD_BODIES.values():
        server.client.post("/api/redraw", content=body if isinstance(body, str) else b"{}")
    assert server.client.post("/api/redraw", json=LINE).json()["similarity"] > 0.5


# ------------------------------------------------------------------------------------ robot jobs
def test_robot_job_runs_execute_on_the_agents_waypoints_and_serves_only_its_files(server, flower):
    redrawn = server.client.post("/api/redraw", json=drawing_json(flower)).json()
    accepted = server.client.post("/api/execute", json=drawing_json(flower))
    assert accepted.status_code == 202
    job = wait_for_job(server.client, accepted.json()["job"])
    assert job["status"] == "done" and job["progress"] == 1.0 and job["error"] is None, job
    assert job["metrics"]["robot"] == "kinematic" and job["metrics"]["similarity_to_commanded"] > 0.9
    files = {key: server.client.get(url) for key, url in job["downloads"].items()}
    assert set(files) == {"svg", "end_effector_csv", "waypoints_json", "trajectory_json"}
    assert files["waypoints_json"].json()["waypoints"] == redrawn["waypoints"]
    assert files["trajectory_json"].json()["joint_names"][0] == "FrontalRightShoulder"
    assert files["svg"].text.startswith("<svg") and "<polyline" in files["svg"].text
    assert files["end_effector_csv"].text.startswith("index,canvas_x,canvas_y,on_board")
    assert server.client.get(job["executed_image"]).content[:4] == b"\x89PNG"
    job_dir = server.app.state.jobs.get(job["job"]).directory
    assert (job_dir / "run_info.json").is_file() and (job_dir / "drawing.json").is_file()
    for name in ("..%2F..%2Fserve.yaml", "%2Fetc%2Fpasswd", "frames", "nothing.txt"):
        refused = server.client.get(f"/api/jobs/{job['job']}/files/{name}")
        assert refused.status_code == 404 and "error" in refused.json()


def test_robot_jobs_run_on_the_arm_the_server_was_started_with(tmp_path_factory):
    _, running = serve(tmp_path_factory, "jobs.arm=xarm_lite6")
    with running as url, httpx.Client(base_url=url, timeout=120) as client:
        assert client.get("/api/info").json()["arm"] == "xarm_lite6"
        job = wait_for_job(client, client.post("/api/execute", json=LINE).json()["job"])
        assert job["status"] == "done", job
        assert job["metrics"]["arm"] == "xarm_lite6" and job["metrics"]["similarity_to_commanded"] > 0.9


def test_each_robot_job_may_choose_its_arm_and_backend(server):
    """The page's arm and execution choices: one server runs a Panda job and a plotter job side by side."""
    info = server.client.get("/api/info").json()
    assert info["arms"] == ["panda", "teo", "xarm_lite6"] and info["robots"] == ["kinematic", "plotter", "sapien"]
    panda = server.client.post("/api/execute", json={**LINE, "arm": "panda"})
    plot = server.client.post("/api/execute", json={**LINE, "robot": "plotter"})
    panda, plot = (wait_for_job(server.client, response.json()["job"]) for response in (panda, plot))
    assert panda["status"] == "done" and panda["metrics"]["arm"] == "panda" and panda["metrics"]["robot"] == "kinematic"
    assert plot["status"] == "done" and plot["metrics"]["robot"] == "plotter" and "plot_gcode" in plot["downloads"]
    refused = server.client.post("/api/execute", json={**LINE, "arm": "ur5"})
    assert refused.status_code == 422 and refused.json()["error"] == "arm='ur5': expected one of panda, teo, xarm_lite6"


def test_a_full_robot_queue_answers_429(server):
    with ThreadPoolExecutor(3) as pool:
        responses = list(pool.map(lambda _: server.client.post("/api/execute", json=LINE), range(3)))
    assert sorted(r.status_code for r in responses) == [202, 202, 429]
    refused = next(r for r in responses if r.status_code == 429).json()["error"]
    assert "the robot is busy: 2 of at most 2 jobs are queued or running" in refused
    for accepted in (r for r in responses if r.status_code == 202):
        assert wait_for_job(server.client, accepted.json()["job"])["status"] == "done"


def test_failing_and_crashing_jobs_are_reported_and_the_server_keeps_serving(tmp_path_factory):
    # A board 3 m away: every waypoint is out of TEO's reach. Physics without a camera keeps the job
    # that is killed below running for seconds.
    app, running = serve(tmp_path_factory, "jobs.robot=sapien", 'jobs.overrides=["robot.sim.render=off"]')
    with running as url, httpx.Client(base_url=url, timeout=120) as client:
        job = client.post("/api/execute", json=LINE).json()["job"]
        simulating = wait_for_job(client, job, until=("simulating", "done", "failed"))
        assert simulating["stage"] == "simulating" and 0 < simulating["progress"] < 1
        os.kill(app.state.jobs.get(job).pid, signal.SIGKILL)
        crashed = wait_for_job(client, job)
        assert crashed["status"] == "failed" and "the robot process ended unexpectedly (exit code -9)" in crashed["error"]
        assert client.post("/api/redraw", json=LINE).status_code == 200

    app, running = serve(tmp_path_factory, 'jobs.overrides=["arm.board.centre=[3.0,-0.4,0.2]"]')
    with running as url, httpx.Client(base_url=url, timeout=120) as client:
        failed = wait_for_job(client, client.post("/api/execute", json=LINE).json()["job"])
        assert failed["status"] == "failed" and "UnreachableWaypointsError" in failed["error"] and "unreachable by TEO's right arm" in failed["error"]
        assert client.post("/api/redraw", json=LINE).status_code == 200
        again = wait_for_job(client, client.post("/api/execute", json=LINE).json()["job"])
        assert again["status"] == "failed"  # the worker goes on with the next job


def test_a_plotter_job_links_its_svg_hpgl_and_gcode(tmp_path_factory, flower):
    app, running = serve(tmp_path_factory, "jobs.robot=plotter")
    with running as url, httpx.Client(base_url=url, timeout=120) as client:
        assert client.get("/api/info").json()["robot"] == "plotter"
        job = wait_for_job(client, client.post("/api/execute", json=drawing_json(flower)).json()["job"], timeout=600)
        assert job["status"] == "done" and job["stage"] == "done", job
        metrics = job["metrics"]
        assert metrics["robot"] == "plotter" and metrics["strokes"] > 0 and metrics["pen_up_travel_mm"] > 0
        assert set(job["downloads"]) == {"plot_svg", "plot_hpgl", "plot_gcode", "waypoints_json"}
        svg, hpgl, gcode = (client.get(job["downloads"][key]) for key in ("plot_svg", "plot_hpgl", "plot_gcode"))
        assert 'width="21.0cm"' in svg.text and len(re.findall(r"<(?:line|polyline|polygon) ", svg.text)) == metrics["strokes"]
        assert hpgl.text.startswith("IN;") and hpgl.text.count("PD") == metrics["strokes"]
        assert gcode.text.startswith("G21\nG90\n") and gcode.text.count("M3 S90") == metrics["strokes"]
        record = json.loads((app.state.jobs.get(job["job"]).directory / "job.json").read_text())
        assert record["status"] == "done" and record["finished"] >= record["started"]
