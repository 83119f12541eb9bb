"""Sketch with TEO in the browser: ``python -m torchrl_sketch.serve [port=8000] [host=127.0.0.1]``.

A person draws on the page, sees the classifier's guesses, watches the agent redraw the sketch and
TEO execute it. ``app`` holds the FastAPI app and its JSON API, ``schema`` what a request may carry,
``sketcher`` the batched agent and classifier, ``jobs`` the robot jobs, ``static/`` the page.
"""

from torchrl_sketch.serve.app import create_app, serve_in_background

__all__ = ["create_app", "serve_in_background"]
