"""Benchmarks that print figures: ``python -m torchrl_sketch.bench {env,learner,ik,robot,serve,classifier} [--json FILE]``.

Each benchmark lives in ``torchrl_sketch/benchmarks/<name>.py`` and exposes ``run(args) -> dict``;
this entry point prints its figures and, with ``--json``, writes them to a file.
"""

from __future__ import annotations

import argparse
import importlib
import json

BENCHMARKS = ("env", "learner", "ik", "robot", "serve", "classifier")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m torchrl_sketch.bench", description=__doc__)
    parser.add_argument("benchmark", choices=BENCHMARKS)
    parser.add_argument("--json", metavar="FILE", help="also write the figures to FILE as JSON")
    args, rest = parser.parse_known_args(argv)
    module = importlib.import_module(f"torchrl_sketch.benchmarks.{args.benchmark}")
    figures = module.run(module.parser().parse_args(rest))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(figures, f, indent=2)
        print(f"wrote {args.json}")
    return figures


if __name__ == "__main__":
    main()
