"""``python -m torchrl_sketch.serve`` as a person uses it: headless Chromium draws, redraws, runs TEO.

The server is the real command in its own process; the browser is Debian's ``chromium`` driven by
Selenium through the system ``chromedriver`` (both installed by ``.ci/run``); nothing is fetched from
the network. The screenshot of the finished page is saved as ``page.png`` in the test's directory.
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from torchrl_sketch.robot.scene import render_device_available

REPO_ROOT = Path(__file__).resolve().parents[1]
CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
# Headless Chromium on a machine that reaches no network but package registries: without the
# background-networking switches it waits on connections that are refused.
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--window-size=1400,1250",
)
AGENT_INK = (31, 79, 184)  # the colour app.js paints the agent's canvas with


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """The one-command server (TEO in SAPIEN, a small camera) on a free loopback port."""
    run_dir, port = tmp_path_factory.mktemp("serve_run"), free_port()
    command = [
        sys.executable, "-m", "torchrl_sketch.serve", f"port={port}", f"hydra.run.dir={run_dir}",
        'jobs.overrides=["robot.sim.camera_width=192","robot.sim.camera_height=144"]',
    ]
    log = (run_dir / "server.log").open("w")
    process = subprocess.Popen(command, cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 180
    while True:
        if process.poll() is not None:
            raise AssertionError(f"the server exited with {process.returncode}:\n{(run_dir / 'server.log').read_text()}")
        try:
            httpx.get(f"{url}/api/info", timeout=2).raise_for_status()
            break
        except httpx.HTTPError:
            if time.monotonic() > deadline:
                process.kill()
                raise AssertionError(f"no answer from {url} after 180 s:\n{(run_dir / 'server.log').read_text()}") from None
            time.sleep(0.3)
    yield url, run_dir
    process.terminate()
    process.wait(timeout=30)
    log.close()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if not (CHROMIUM.is_file() and CHROMEDRIVER.is_file()):
        pytest.skip("needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver; .ci/run does)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={tmp_path_factory.mktemp('chromium_profile')}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    yield driver
    driver.quit()


def wait_until(condition, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def test_one_command_serves_the_page_and_records_its_run(server):
    url, run_dir = server
    page = httpx.get(url)
    assert page.status_code == 200 and '<canvas id="draw"' in page.text
    for asset in re.findall(r'(?:src|href)="(/static/[^"]+)"', page.text):
        assert httpx.get(url + asset).status_code == 200
    assert not re.search(r'(?:src|href)="(?:https?:)?//', page.text)  # no CDN: the page works offline
    info = json.loads((run_dir / "run_info.json").read_text())
    assert info["config"]["port"] == int(url.rsplit(":", 1)[1]) and info["git"]["commit"]


def test_a_person_draws_sees_guesses_redraws_and_watches_teo(server, browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions import interaction
    from selenium.webdriver.common.actions.action_builder import ActionBuilder
    from selenium.webdriver.common.actions.pointer_input import PointerInput
    from selenium.webdriver.common.by import By

    url, _ = server
    browser.get(url)
    wait_until(lambda: browser.find_element(By.ID, "category-count").text == "345", 30, "/api/info on the page")
    assert "It knows 345 categories" in browser.find_element(By.CSS_SELECTOR, "details.hint summary").text
    canvas = browser.find_element(By.ID, "draw")

    # Two sides of a triangle with the mouse (offsets from the canvas centre), the third with a finger.
    ActionChains(browser).move_to_element_with_offset(canvas, -120, 110).click_and_hold() \
        .move_by_offset(60, -110).move_by_offset(60, -110).move_by_offset(60, 110).move_by_offset(60, 110).release().perform()
    finger = ActionBuilder(browser, mouse=PointerInput(interaction.POINTER_TOUCH, "finger"))
    finger.pointer_action.move_to(canvas, 120, 110).pointer_down()
    for x in (60, 0, -60, -120):
        finger.pointer_action.move_to(canvas, x, 110)
    finger.pointer_action.pointer_up()
    finger.perform()
    assert browser.execute_script("return strokes.map((s) => s.xs.length)") == [5, 5]

    latest_guesses = """const list = document.getElementById('guesses');
        return list.dataset.answered === String(classifySequence) ? [...list.children].map((li) => li.textContent) : null;"""
    guesses = wait_until(lambda: browser.execute_script(latest_guesses), 30, "the classifier's guesses on both strokes")
    assert len(guesses) == 3 and guesses[0].startswith("triangle"), guesses

    browser.find_element(By.ID, "redraw").click()
    wait_until(lambda: browser.find_element(By.ID, "agent").get_attribute("data-state") == "done", 60, "the agent's redraw")
    ink = browser.execute_script(
        """const c = document.getElementById('agent'), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
           let n = 0; for (let i = 0; i < d.length; i += 4) n += d[i] === arguments[0] && d[i + 1] === arguments[1] && d[i + 2] === arguments[2];
           return n;""",
        *AGENT_INK,
    )
    assert ink > 2000, f"the agent's canvas shows {ink} ink pixels"
    similarity = browser.find_element(By.ID, "similarity").text
    assert re.fullmatch(r"similarity \d+\.\d% · 1 − MSE \d+\.\d% \(blank canvas \d+\.\d%\)", similarity), similarity
    assert float(similarity.split()[1].rstrip("%")) > 50  # a triangle is easy to retrace

    browser.find_element(By.ID, "teo").click()
    wait_until(lambda: browser.find_element(By.ID, "stage").text.startswith(("Done", "The robot job failed")), 240, "TEO's job")
    assert browser.find_element(By.ID, "stage").text.startswith("Done"), browser.find_element(By.ID, "stage").text
    if render_device_available():  # the camera needs a Vulkan device (.ci/run installs lavapipe)
        video = browser.find_element(By.CSS_SELECTOR, "#video-frame img")
        assert video.get_attribute("src").endswith("/execution.gif")
        # The page says "Done" as it sets the recording's src; the GIF then loads in the background.
        wait_until(lambda: browser.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 0", video), 30, "the recording")
    else:
        assert "no Vulkan device" in browser.find_element(By.ID, "stage").text
    wait_until(lambda: browser.execute_script("return document.getElementById('executed').naturalWidth") == 512, 30, "TEO's ink")
    links = {a.get_attribute("id"): a.get_attribute("href") for a in browser.find_elements(By.CSS_SELECTOR, "#downloads a")}
    assert httpx.get(links["download-svg"]).text.startswith("<svg")
    assert httpx.get(links["download-csv"]).text.startswith("index,canvas_x")
    assert "waypoints" in httpx.get(links["download-waypoints"]).json()

    loaded = browser.execute_script("return performance.getEntriesByType('resource').map((e) => e.name)")
    assert all(name.startswith((url, "data:", "blob:")) for name in loaded), loaded
    errors = [entry for entry in browser.get_log("browser") if entry["level"] == "SEVERE"]
    assert not errors, errors

    screenshot = tmp_path / "page.png"
    assert browser.save_screenshot(str(screenshot))
    import cv2

    image = cv2.imread(str(screenshot))
    assert image.shape[1] >= 1000 and np.std(image) > 10
