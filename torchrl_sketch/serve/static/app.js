// Sketch with TEO: the page. Draw with pointer events (mouse, pen, touch), send the strokes in
// Quick, Draw!'s simplified form ([[x...], [y...]] per stroke, canvas pixels) to the JSON API,
// animate the agent's waypoints, follow the robot job. No library, nothing from the network.
"use strict";

const $ = (id) => document.getElementById(id);
const drawCanvas = $("draw");
const agentCanvas = $("agent");
const draw = drawCanvas.getContext("2d");
const agent = agentCanvas.getContext("2d");

const CLASSIFY_INTERVAL_MS = 300;  // live guesses while a stroke is being drawn
const MIN_POINT_DISTANCE = 2;      // canvas pixels between recorded points
const JOB_POLL_MS = 700;

let strokes = [];          // [{xs: [...], ys: [...]}]
let activeStroke = null;
let lastClassify = 0;
let classifySequence = 0;
let redrawn = null;        // the last /api/redraw answer and the strokes it was for
let animation = null;

// ------------------------------------------------------------------------------------ helpers
function showMessage(text) {
  const box = $("message");
  box.textContent = text || "";
  box.hidden = !text;
}

function drawingJson(list) {
  return { drawing: list.map((s) => [s.xs, s.ys]) };
}

async function api(path, body) {
  const response = await fetch(path, body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  });
  let answer;
  try { answer = await response.json(); } catch { answer = { error: `${response.status} ${response.statusText}` }; }
  if (!response.ok) throw new Error(answer.error || `${response.status} ${response.statusText}`);
  return answer;
}

function percent(value) { return `${(100 * value).toFixed(1)}%`; }

function showGuesses(list, guesses) {
  list.replaceChildren();
  for (const guess of guesses) {
    const item = document.createElement("li");
    const bar = document.createElement("span");
    bar.className = "bar";
    bar.style.width = `${Math.max(2, 120 * guess.probability)}px`;
    item.append(`${guess.category} ${percent(guess.probability)}`, bar);
    list.append(item);
  }
}

function emptyList(list, text) {
  const item = document.createElement("li");
  item.className = "empty";
  item.textContent = text;
  list.replaceChildren(item);
}

// ---------------------------------------------------------------------------- person's canvas
function paintPerson() {
  draw.fillStyle = "#fff";
  draw.fillRect(0, 0, drawCanvas.width, drawCanvas.height);
  draw.strokeStyle = "#1d2433";
  draw.fillStyle = "#1d2433";
  draw.lineWidth = 5;
  draw.lineCap = "round";
  draw.lineJoin = "round";
  for (const stroke of strokes) {
    if (stroke.xs.length === 1) {
      draw.beginPath();
      draw.arc(stroke.xs[0], stroke.ys[0], 2.5, 0, 2 * Math.PI);
      draw.fill();
      continue;
    }
    draw.beginPath();
    draw.moveTo(stroke.xs[0], stroke.ys[0]);
    for (let i = 1; i < stroke.xs.length; i++) draw.lineTo(stroke.xs[i], stroke.ys[i]);
    draw.stroke();
  }
  $("redraw").disabled = strokes.length === 0;
  $("undo").disabled = strokes.length === 0;
}

function canvasPoint(event) {
  const box = drawCanvas.getBoundingClientRect();
  const x = ((event.clientX - box.left) * drawCanvas.width) / box.width;
  const y = ((event.clientY - box.top) * drawCanvas.height) / box.height;
  return [Math.round(x * 10) / 10, Math.round(y * 10) / 10];
}

drawCanvas.addEventListener("pointerdown", (event) => {
  event.preventDefault();
  drawCanvas.setPointerCapture(event.pointerId);
  const [x, y] = canvasPoint(event);
  activeStroke = { xs: [x], ys: [y] };
  strokes.push(activeStroke);
  paintPerson();
});

drawCanvas.addEventListener("pointermove", (event) => {
  if (!activeStroke) return;
  const [x, y] = canvasPoint(event);
  const n = activeStroke.xs.length;
  if (Math.hypot(x - activeStroke.xs[n - 1], y - activeStroke.ys[n - 1]) < MIN_POINT_DISTANCE) return;
  activeStroke.xs.push(x);
  activeStroke.ys.push(y);
  paintPerson();
  if (performance.now() - lastClassify > CLASSIFY_INTERVAL_MS) classify();
});

function endStroke() {
  if (!activeStroke) return;
  activeStroke = null;
  classify();
}
drawCanvas.addEventListener("pointerup", endStroke);
drawCanvas.addEventListener("pointercancel", endStroke);

$("undo").addEventListener("click", () => { strokes.pop(); paintPerson(); classify(); });
$("clear").addEventListener("click", () => { strokes = []; paintPerson(); classify(); });

// -------------------------------------------------------------------------------- live guesses
async function classify() {
  lastClassify = performance.now();
  const sequence = ++classifySequence;
  if (strokes.length === 0) { emptyList($("guesses"), "draw to see its guesses"); return; }
  try {
    const answer = await api("/api/classify", drawingJson(strokes));
    if (sequence === classifySequence) {
      showGuesses($("guesses"), answer.guesses);
      $("guesses").dataset.answered = String(sequence);  // the guesses shown are for the strokes shown
    }
  } catch (error) {
    if (sequence === classifySequence) showMessage(`Guessing failed: ${error.message}`);
  }
}

// ----------------------------------------------------------------------------- agent's redraw
function loadImage(base64) {
  return new Promise((resolve, reject) => {
    const image = new Image();
    image.onload = () => resolve(image);
    image.onerror = () => reject(new Error("the server sent an unreadable PNG"));
    image.src = `data:image/png;base64,${base64}`;
  });
}

// The binary canvas PNG (black ink on white) painted in one colour, scaled without smoothing.
function paintCanvasImage(image, colour) {
  const size = image.width;
  const scratch = document.createElement("canvas");
  scratch.width = scratch.height = size;
  const context = scratch.getContext("2d");
  context.drawImage(image, 0, 0);
  const pixels = context.getImageData(0, 0, size, size);
  const [r, g, b] = colour;
  for (let i = 0; i < pixels.data.length; i += 4) {
    const ink = pixels.data[i] < 128;
    pixels.data[i] = r; pixels.data[i + 1] = g; pixels.data[i + 2] = b;
    pixels.data[i + 3] = ink ? 255 : 0;
  }
  context.putImageData(pixels, 0, 0);
  agent.imageSmoothingEnabled = false;
  agent.drawImage(scratch, 0, 0, agentCanvas.width, agentCanvas.height);
}

function animateWaypoints(answer, referenceImage, inkImage) {
  if (animation) cancelAnimationFrame(animation);
  const scale = agentCanvas.width / answer.canvas_size;
  const centre = (v) => (v + 0.5) * scale;
  const waypoints = answer.waypoints;
  const movesPerFrame = Math.max(1, Math.ceil(waypoints.length / 120));  // about two seconds
  let k = 1;
  agentCanvas.dataset.state = "animating";

  function background() {
    agent.fillStyle = "#fff";
    agent.fillRect(0, 0, agentCanvas.width, agentCanvas.height);
    paintCanvasImage(referenceImage, [201, 211, 230]);
  }
  background();
  agent.lineCap = "round";
  agent.lineJoin = "round";

  function move(i, drawInk) {
    const [x0, y0] = waypoints[i - 1];
    const [x1, y1, penDown] = waypoints[i];
    if ((x0 === x1 && y0 === y1 && !penDown) || (penDown && !drawInk)) return;
    agent.beginPath();
    agent.moveTo(centre(x0), centre(y0));
    agent.lineTo(centre(x1), centre(y1));
    agent.setLineDash(penDown ? [] : [scale, scale]);
    agent.strokeStyle = penDown ? "#1f4fb8" : "#e08a1e";
    agent.lineWidth = penDown ? 2 * scale : Math.max(1, scale / 3);
    agent.stroke();
    agent.setLineDash([]);
  }

  function frame() {
    for (let end = Math.min(waypoints.length, k + movesPerFrame); k < end; k++) move(k, true);
    if (k < waypoints.length) {
      animation = requestAnimationFrame(frame);
      return;
    }
    // The end: the agent's exact canvas (its line model) over the reference, and its pen-up travel.
    background();
    paintCanvasImage(inkImage, [31, 79, 184]);
    for (let i = 1; i < waypoints.length; i++) move(i, false);
    agentCanvas.dataset.state = "done";
    animation = null;
  }
  animation = requestAnimationFrame(frame);
}

$("redraw").addEventListener("click", async () => {
  if (strokes.length === 0) return;
  showMessage("");
  const sent = strokes.map((s) => ({ xs: [...s.xs], ys: [...s.ys] }));
  $("redraw").disabled = true;
  $("similarity").textContent = "The agent is redrawing…";
  agentCanvas.dataset.state = "waiting";
  try {
    const answer = await api("/api/redraw", drawingJson(sent));
    redrawn = { answer, strokes: sent };
    const [referenceImage, inkImage] = await Promise.all([loadImage(answer.reference_png), loadImage(answer.canvas_png)]);
    animateWaypoints(answer, referenceImage, inkImage);
    $("similarity").textContent =
      `similarity ${percent(answer.similarity)} · 1 − MSE ${percent(answer.mse_similarity)} ` +
      `(blank canvas ${percent(answer.blank_mse_similarity)})`;
    showGuesses($("guesses"), answer.guesses);
    showGuesses($("agent-guesses"), answer.agent_guesses);
    const blob = new Blob([JSON.stringify({ canvas_size: answer.canvas_size, waypoints: answer.waypoints })], { type: "application/json" });
    const link = $("waypoints-download");
    if (link.href) URL.revokeObjectURL(link.href);
    link.href = URL.createObjectURL(blob);
    link.hidden = false;
    $("teo").disabled = false;
  } catch (error) {
    agentCanvas.dataset.state = "failed";
    $("similarity").textContent = "";
    showMessage(`Redraw failed: ${error.message}`);
  } finally {
    $("redraw").disabled = strokes.length === 0;
  }
});

// ---------------------------------------------------------------------------------- robot job
function setProgress(fraction, state) {
  const bar = $("progress-bar");
  bar.style.width = `${Math.round(100 * fraction)}%`;
  bar.className = state;
  bar.parentElement.setAttribute("aria-valuenow", String(Math.round(100 * fraction)));
}

// The camera's recording: the animated GIF where there is one (any browser plays it), else the video.
function showVideo(job) {
  const frame = $("video-frame");
  frame.replaceChildren();
  const url = job && (job.gif || job.video);
  if (!url) { frame.hidden = true; return; }
  const player = document.createElement(job.gif ? "img" : "video");
  player.src = url;
  if (job.gif) player.alt = "TEO drawing the sketch in SAPIEN";
  else { player.controls = true; player.autoplay = true; player.loop = true; player.muted = true; }
  frame.append(player);
  frame.hidden = false;
}

// A pen plotter's job (robot=plotter): its paper as the picture, the plot files, strokes and pen-up travel.
function showPlot(job) {
  const d = job.downloads || {};
  for (const [id, key] of [["download-svg", "svg"], ["download-csv", "end_effector_csv"]]) $(id).hidden = !d[key];
  $("plot-downloads").hidden = !d.plot_svg;
  $("executed-caption").textContent = d.plot_svg ? "the plot on its paper (plot.svg)" : "ink TEO left on the board";
  $("executed").alt = d.plot_svg ? "the plot on its paper" : "the sketch TEO executed";
  if (!d.plot_svg) return;
  $("download-plot-svg").href = d.plot_svg;
  $("download-plot-hpgl").href = d.plot_hpgl || "";
  $("download-plot-gcode").href = d.plot_gcode || "";
  $("executed").src = d.plot_svg;
  $("executed-figure").hidden = false;
  const m = job.metrics;
  $("robot-scores").textContent = `${m.strokes} strokes, ${m.drawn_length_mm.toFixed(0)} mm of ink, ` +
    `${m.pen_up_travel_mm.toFixed(0)} mm pen-up travel on ${m.paper} paper` + (m.linesort ? " (linesorted)" : "");
}

function showJob(job) {
  if (job.status === "done") {
    setProgress(1, "");
    const m = job.metrics || {};
    $("stage").textContent = `Done in ${job.elapsed_s.toFixed(1)} s (${m.robot || "robot"}; ${m.render_note || "no camera"}).`;
    showVideo(job);
    $("executed").src = job.executed_image || "";
    $("executed-figure").hidden = !job.executed_image;
    if (m.similarity_to_commanded !== undefined) {
      $("robot-scores").textContent = `TEO's ink vs the agent's canvas: similarity ${percent(m.similarity_to_commanded)}`;
    }
    const d = job.downloads || {};
    $("download-svg").href = d.svg || "";
    $("download-csv").href = d.end_effector_csv || "";
    $("download-waypoints").href = d.waypoints_json || "";
    $("downloads").hidden = false;
    showPlot(job);
  } else if (job.status === "failed" || job.status === "cancelled") {
    setProgress(1, "failed");
    $("stage").textContent = `The robot job ${job.status === "failed" ? "failed" : "was cancelled"}: ${job.error}`;
  } else {
    setProgress(Math.max(job.progress, 0.02), "running");
    $("stage").textContent = `${job.status === "queued" ? "Waiting for the robot" : job.stage}… ${job.elapsed_s.toFixed(0)} s`;
  }
}

$("teo").addEventListener("click", async () => {
  if (!redrawn) return;
  showMessage("");
  $("teo").disabled = true;
  $("downloads").hidden = true;
  $("robot-scores").textContent = "";
  showVideo(null);
  $("executed-figure").hidden = true;
  setProgress(0.02, "running");
  $("stage").textContent = "Sending the agent's strokes to TEO…";
  try {
    const choice = { robot: $("robot-choice").value, arm: $("arm-choice").value };
    const { job } = await api("/api/execute", { ...drawingJson(redrawn.strokes), ...choice });
    for (;;) {
      const status = await api(`/api/jobs/${job}`);
      showJob(status);
      if (["done", "failed", "cancelled"].includes(status.status)) break;
      await new Promise((resolve) => setTimeout(resolve, JOB_POLL_MS));
    }
  } catch (error) {
    setProgress(0, "");
    $("stage").textContent = "";
    showMessage(`Draw with TEO: ${error.message}`);
  } finally {
    $("teo").disabled = false;
  }
});

// ------------------------------------------------------------------- arm and execution backend
const ARM_NAMES = { teo: "TEO (humanoid)", panda: "Franka Panda", xarm_lite6: "UFactory xArm Lite 6" };
const ROBOT_NAMES = { sapien: "simulated in SAPIEN", kinematic: "kinematics only", plotter: "pen plotter: SVG, HPGL, G-code" };

function fillChoices(id, names, chosen, labels) {
  const select = $(id);
  select.replaceChildren(...names.map((name) => new Option(labels[name] || name, name, name === chosen, name === chosen)));
  select.addEventListener("change", showRobotMode);
}

function showRobotMode() {
  const robot = $("robot-choice").value;
  $("robot-mode").textContent = ROBOT_NAMES[robot] || `robot=${robot}`;
  $("arm-choice").disabled = robot === "plotter";  // a plotter has no arm
}

// ------------------------------------------------------------------------------------ start-up
async function start() {
  paintPerson();
  agent.fillStyle = "#fff";
  agent.fillRect(0, 0, agentCanvas.width, agentCanvas.height);
  try {
    const info = await api("/api/info");
    $("category-count").textContent = `${info.categories.length}`;
    $("categories").textContent = info.categories.join(", ");
    fillChoices("arm-choice", info.arms, info.arm, ARM_NAMES);
    fillChoices("robot-choice", info.robots, info.robot, ROBOT_NAMES);
    showRobotMode();
  } catch (error) {
    showMessage(`The server did not answer: ${error.message}`);
  }
}
start();
