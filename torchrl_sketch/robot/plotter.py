"""``robot=plotter``: the agent's strokes as files for a pen plotter (``conf/robot/plotter.yaml``).

The pen-down runs of the waypoints become one vpype document: laid out on the paper (scaled, aspect
kept, to fill it inside the margin, centred), optionally reordered by vpype's ``linesort``, then
written by vpype as ``plot.svg`` (millimetres), ``plot.hpgl`` (``write`` with an HP-GL device
profile) and ``plot.gcode`` (vpype-gcode's ``gwrite`` with a profile made from ``plot.gcode``).
No arm, no simulation and no Vulkan device is involved.
"""

from __future__ import annotations

import copy
import logging
import shlex
from pathlib import Path

import numpy as np
import vpype as vp
import vpype_cli
from omegaconf import DictConfig

from torchrl_sketch.config import paper_size_mm
from torchrl_sketch.robot.outputs import pen_down_strokes

PROFILE = "torchrl_sketch"
"""Name of the HP-GL device profile (``hpgl.device=generic``) and of the ``gwrite`` profile built from the config."""
GENERIC_UNIT_MM = 0.025  # HP-GL's plotter unit: 40 per millimetre
PLOT_FILES = ("plot.svg", "plot.hpgl", "plot.gcode")
MM = vp.convert_length("mm")  # vpype's unit (CSS pixels) per millimetre


def strokes_document(strokes: list[np.ndarray]) -> vp.Document:
    """Polylines ``[n, 2]`` (canvas pixels, y down) as one layer of a vpype document, in their order."""
    document = vp.Document()
    document.add(vp.LineCollection([stroke[:, 0] + 1j * stroke[:, 1] for stroke in strokes]), layer_id=1)
    return document


def vpype_pipeline(pipeline: str, document: vp.Document) -> vp.Document:
    """``vpype_cli.execute``, keeping the root logger's level (vpype's command line sets it to WARNING)."""
    root = logging.getLogger()
    level = root.level
    try:
        return vpype_cli.execute(pipeline, document)
    finally:
        root.setLevel(level)


def lay_out(document: vp.Document, plot: DictConfig) -> vp.Document:
    """``document`` fitted inside the margin of ``plot``'s paper (vpype ``layout``), with the pen's width and colour."""
    width, height = paper_size_mm(plot)
    orientation = "--landscape " if plot.orientation.value == "landscape" else ""
    return vpype_pipeline(f"layout {orientation}--fit-to-margins {plot.margin_mm:g}mm {width:g}x{height:g}mm "
                          f"penwidth {plot.pen_width_mm:g}mm color black", document)


def linesorted(document: vp.Document) -> vp.Document:
    """A copy of ``document`` in vpype's ``linesort`` order (strokes reordered and possibly reversed)."""
    return vpype_pipeline("linesort", copy.deepcopy(document))


def register_profiles(plot: DictConfig) -> str:
    """Put the HP-GL device (``generic``) and ``gwrite`` profiles of ``plot`` into vpype's config; the HP-GL paper's name."""
    width, height = paper_size_mm(plot)
    config = vp.config_manager.config
    config.setdefault("device", {})[PROFILE] = {
        "name": "generic HP-GL plotter",
        "plotter_unit_length": f"{GENERIC_UNIT_MM}mm",
        "pen_count": 1,
        "paper": [{
            "name": "page", "paper_size": [f"{width}mm", f"{height}mm"], "y_axis_up": True,
            "origin_location": ["0mm", f"{height}mm"],  # (0, 0) at the bottom-left corner
            "x_range": [0, int(width / GENERIC_UNIT_MM)], "y_range": [0, int(height / GENERIC_UNIT_MM)],
        }],
    }
    gcode = plot.gcode

    def block(lines) -> str:
        return "".join(f"{line}\n" for line in lines).replace("{", "{{").replace("}", "}}")

    config.setdefault("gwrite", {})[PROFILE] = {
        "unit": "mm",
        "vertical_flip": bool(gcode.vertical_flip),
        "document_start": block([*gcode.start, *gcode.pen_up]),
        "segment_first": f"G0 X{{x:.3f}} Y{{y:.3f}} F{gcode.travel_feed_mm_min:g}\n" + block(gcode.pen_down),
        "segment": f"G1 X{{x:.3f}} Y{{y:.3f}} F{gcode.draw_feed_mm_min:g}\n",
        "line_end": block(gcode.pen_up),
        "document_end": block(gcode.end),
    }
    return "page" if plot.hpgl.device.value == "generic" else plot.paper.value


def document_metrics(document: vp.Document) -> dict:
    """Stroke count, drawn length and pen-up travel between strokes (mm) of a laid-out document."""
    return {
        "strokes": sum(len(layer) for layer in document.layers.values()),
        "drawn_length_mm": document.length() / MM,
        "pen_up_travel_mm": document.pen_up_length() / MM,
    }


def write_plot(waypoints: np.ndarray, plot: DictConfig, out_dir: Path) -> dict:
    """Write ``plot.svg``, ``plot.hpgl`` and ``plot.gcode`` of ``waypoints`` (rows ``(x, y, pen_down)``) into ``out_dir``.

    Returns the plot's metrics: strokes, drawn length and pen-up travel (mm) as written, and the pen-up
    travel of the agent's own order and of ``linesort``'s, so either choice can be weighed.
    """
    strokes = pen_down_strokes(np.asarray(waypoints))
    if not strokes:
        raise ValueError("the waypoints hold no pen-down move: there is nothing to plot")
    extent = np.ptp(np.concatenate(strokes), axis=0)
    if not extent.any():
        raise ValueError(f"every pen-down move of the waypoints is at the point {strokes[0][0].tolist()}: "
                         "a drawing of no extent cannot be scaled to the paper")
    agent_order = lay_out(strokes_document(strokes), plot)
    sorted_order = linesorted(agent_order)
    document = sorted_order if plot.linesort else agent_order
    page = register_profiles(plot)
    out_dir = Path(out_dir)
    with (out_dir / "plot.svg").open("w") as svg:
        vp.write_svg(svg, document, set_date=False)
    with (out_dir / "plot.hpgl").open("w") as hpgl:
        vp.write_hpgl(hpgl, document, page_size=page, landscape=plot.orientation.value == "landscape", center=False,
                      device=PROFILE if plot.hpgl.device.value == "generic" else plot.hpgl.device.value,
                      velocity=plot.hpgl.velocity_cm_s, absolute=True, quiet=True)
    vpype_pipeline(f"gwrite --profile {PROFILE} {shlex.quote(str(out_dir / 'plot.gcode'))}", document)
    left, top, right, bottom = agent_order.bounds()
    drawing_mm = np.array([right - left, bottom - top]) / MM
    return {
        **document_metrics(document),
        "pen_up_travel_agent_order_mm": document_metrics(agent_order)["pen_up_travel_mm"],
        "pen_up_travel_linesort_mm": document_metrics(sorted_order)["pen_up_travel_mm"],
        "linesort": bool(plot.linesort),
        "paper": plot.paper.value,
        "paper_size_mm": list(paper_size_mm(plot)),
        "drawing_size_mm": drawing_mm.tolist(),
        "mm_per_canvas_px": float(drawing_mm.max() / extent.max()),  # one scale for both axes (aspect kept)
        "hpgl_device": plot.hpgl.device.value,
        "files": list(PLOT_FILES),
    }
