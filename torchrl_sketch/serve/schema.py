"""What the JSON API accepts: a drawing in Quick, Draw!'s simplified stroke form, within set limits.

A request body is parsed and validated in one step by pydantic (``DrawingRequest.model_validate_json``),
so malformed JSON, a wrong shape, a non-numeric or non-finite coordinate and a limit overstepped all
end as one :class:`pydantic.ValidationError`; :func:`describe_errors` turns it into the sentence the
client gets back, naming the stroke and the point (``stroke 2, y[5]: Input should be a finite number``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator
from pydantic_core import PydanticCustomError

from torchrl_sketch.data import Drawing

Coordinate = Annotated[float, Field(strict=True, allow_inf_nan=False)]
"""A JSON number (an integer or a float; no string, boolean, NaN or infinity)."""

Stroke = tuple[list[Coordinate], list[Coordinate]]
"""``[[x0, x1, ...], [y0, y1, ...]]``, as in the Quick, Draw! simplified files."""


@dataclass(frozen=True)
class DrawingLimits:
    """The largest drawing a request may carry (``conf/serve.yaml``'s ``limits``)."""

    max_body_bytes: int
    max_strokes: int
    max_points: int
    max_abs_coordinate: float


class DrawingRequest(BaseModel):
    """``{"drawing": [[[x0, x1, ...], [y0, y1, ...]], ...]}``: strokes in any coordinate range.

    Other keys are ignored, so a line of a Quick, Draw! ndjson file is a valid request as it is.
    Validate with ``model_validate_json(body, context={"limits": DrawingLimits(...)})``.
    """

    model_config = ConfigDict(extra="ignore")

    drawing: list[Stroke]

    @field_validator("drawing")
    @classmethod
    def _within_limits(cls, strokes: list[Stroke], info: ValidationInfo) -> list[Stroke]:
        limits: DrawingLimits = info.context["limits"]
        if not strokes:
            raise PydanticCustomError("no_strokes", "the drawing has no strokes; draw something first")
        if len(strokes) > limits.max_strokes:
            raise PydanticCustomError(
                "too_many_strokes", "the drawing has {count} strokes; at most {limit} are accepted",
                {"count": len(strokes), "limit": limits.max_strokes},
            )
        points = 0
        for index, (xs, ys) in enumerate(strokes):
            if len(xs) != len(ys):
                raise PydanticCustomError(
                    "unequal_lengths", "stroke {index} has {x} x values but {y} y values; they must pair up",
                    {"index": index, "x": len(xs), "y": len(ys)},
                )
            if not xs:
                raise PydanticCustomError("empty_stroke", "stroke {index} has no points", {"index": index})
            largest = max(max(map(abs, xs)), max(map(abs, ys)))
            if largest > limits.max_abs_coordinate:
                raise PydanticCustomError(
                    "coordinate_too_large", "stroke {index} has a coordinate of magnitude {value}; at most {limit} is accepted",
                    {"index": index, "value": f"{largest:g}", "limit": f"{limits.max_abs_coordinate:g}"},
                )
            points += len(xs)
        if points > limits.max_points:
            raise PydanticCustomError(
                "too_many_points", "the drawing has {count} points; at most {limit} are accepted",
                {"count": points, "limit": limits.max_points},
            )
        return strokes

    def to_drawing(self) -> Drawing:
        """The strokes as a :class:`Drawing` (float ``[n, 2]`` arrays), the type every pipeline stage reads."""
        strokes = [np.column_stack([np.asarray(xs, np.float64), np.asarray(ys, np.float64)]) for xs, ys in self.drawing]
        return Drawing(strokes=strokes, category="unknown", key_id="request")


class ExecuteRequest(DrawingRequest):
    """``POST /api/execute``: the drawing, and optionally the execution backend (``robot``: a
    ``conf/robot`` name, e.g. ``sapien`` or ``plotter``) and the ``arm`` (a ``conf/arm`` name);
    either left out is the server's ``jobs.robot`` / ``jobs.arm``."""

    robot: str | None = None
    arm: str | None = None


def describe_location(location: tuple[int | str, ...]) -> str:
    """``("drawing", 2, 1, 5)`` -> ``"stroke 2, y[5]"``: where in the request an error is."""
    if not location:
        return "body"
    if location[0] != "drawing" or len(location) == 1:
        return ".".join(map(str, location))
    parts = [f"stroke {location[1]}"]
    if len(location) > 2:
        axis = {0: "x", 1: "y"}.get(location[2], f"[{location[2]}]")
        parts.append(axis if len(location) == 3 else f"{axis}[{location[3]}]")
    return ", ".join(parts)


def describe_errors(error: ValidationError) -> tuple[bool, str]:
    """``(is_malformed_json, message)``: the first few problems of a request, one sentence each."""
    problems = error.errors(include_url=False)
    if problems and problems[0]["type"] == "json_invalid":
        return True, f"malformed JSON: {problems[0]['msg'].removeprefix('Invalid JSON: ')}"
    sentences = []
    for problem in problems[:3]:
        value = problem.get("input")
        shown = f" (got {_short(value)})" if problem["type"] in ("finite_number", "float_type", "list_type", "tuple_type") else ""
        sentences.append(f"{describe_location(problem['loc'])}: {problem['msg']}{shown}")
    more = len(problems) - len(sentences)
    if more > 0:
        sentences.append(f"and {more} more")
    return False, "; ".join(sentences)


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


__all__ = ["DrawingLimits", "DrawingRequest", "ValidationError", "describe_errors", "describe_location"]
