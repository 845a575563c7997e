"""The ``reproduce`` subcommand: run one published article scenario offline, write CSV/PNG, print thesis vs run."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from gateway.contract.cli_options import positive_float

logger = logging.getLogger(__name__)

#: Default output directory for reproduction runs.
DEFAULT_OUT = Path("runs/reproduce")


def add_reproduce_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``reproduce article1|article2|article3`` on a subparsers object."""
    p = subparsers.add_parser(
        "reproduce",
        help="reproduce a published run offline (Article 1, 2 or 3)",
        description="Run a thesis scenario in-process, write DIR/<name>.csv and .png, print thesis vs run.",
    )
    p.add_argument("article", choices=("article1", "article2", "article3"), help="which article's runs")
    p.add_argument("--sim", type=int, help="simulation number (article1: 1-4, article2 full-scale: 1-4, article3: 1-5)")
    p.add_argument("--experiment", type=int, help="experiment number (article2: 1-4)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT})")
    p.add_argument("--no-plot", action="store_true", help="write the CSV only")
    p.add_argument("--seed", type=int, default=1, help="seed of the noise generator (article1, article2)")
    p.add_argument("--duration", type=positive_float, metavar="RIG_S",
                   help="shorten the run to this many seconds of simulated rig time (default: as published)")
    p.add_argument(
        "--text-variant",
        action="store_true",
        help="article3: run the product default (thesis-text) seeker instead of the reference variant (simN_text.*)",
    )
    p.add_argument("--formation-guard", action="store_true",
                   help="article3: add the formation-change guard (not in the article; simN_guard.*)")
    p.set_defaults(func=run_reproduce)
    return p


def run_reproduce(args: argparse.Namespace) -> int:
    """Dispatch to the article module; returns the exit code."""
    from gateway.contract.errors import ConfigError

    if args.article == "article3":
        from controller.reproduce import article3

        if args.sim is None:
            raise ConfigError("reproduce article3 needs --sim N (1..5)")
        duration = None if args.duration is None else int(args.duration)
        result = article3.run(args.sim, duration, reference=not args.text_variant, guard=args.formation_guard)
        paths = article3.write(result, args.out, plot=not args.no_plot)
        text = article3.report(result)
    elif args.article == "article2" and args.sim is not None:
        from controller.reproduce import openlab

        result_ol = openlab.run(args.sim, seed=args.seed, duration_s=args.duration)
        paths = openlab.write(result_ol, args.out, plot=not args.no_plot)
        text = openlab.report(result_ol)
    elif args.article == "article2":
        from controller.reproduce import article2

        if args.experiment is None:
            raise ConfigError("reproduce article2 needs --experiment N (1..4, lab rig) or --sim N (1..4, full scale)")
        result2 = article2.run(args.experiment, seed=args.seed, duration_s=args.duration)
        paths = article2.write(result2, args.out, plot=not args.no_plot)
        text = article2.report(result2)
    else:
        from controller.reproduce import article1

        if args.sim is None:
            raise ConfigError("reproduce article1 needs --sim N (1..4)")
        result1 = article1.run(args.sim, seed=args.seed, duration_s=args.duration)
        paths = article1.write(result1, args.out, plot=not args.no_plot)
        baseline = None
        if article1.simulation(args.sim).torque_limit_nm is not None and args.duration is None:
            # The thesis compares the constrained run's time for three stands with the unconstrained one.
            baseline = article1.run(args.sim - 1, seed=args.seed)
        text = article1.report(result1, baseline)
    print(text)
    for path in paths:
        print(f"wrote {path}")
    return 0
