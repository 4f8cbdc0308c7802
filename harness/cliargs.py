"""Range-checked number flags for the `harness` command line: a bad value is refused by
argparse (exit 2) with the flag, the value and the allowed range in one line."""
from __future__ import annotations

import argparse

from harness.units import POSITIVE, Range

AT_LEAST_ONE = Range(1, None)


def number(kind: type = float, rng: Range = POSITIVE, unit: str = ""):
    """An argparse ``type=`` that parses ``kind`` (int or float) and checks ``rng``."""
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
        if v != v or v in (float("inf"), float("-inf")) or not rng.contains(v):
            u = f" {unit}" if unit else ""
            raise argparse.ArgumentTypeError(f"{text}{u} is out of range; allowed: "
                                             f"{rng.text(1.0, unit)}")
        return v
    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


def add_init_flags(parser, init_help: str) -> None:
    """``--init`` (the filter's start: truth, gnss or ground) and ``--align-s`` (its
    stationary time), spelled alike in ``harness fly`` and ``harness stream``."""
    parser.add_argument("--init", default="truth", choices=("truth", "gnss", "ground"),
                        help=init_help)
    parser.add_argument("--align-s", type=float,
                        help="init ground: seconds stationary on the runway from the start")


def add_stationary_flag(parser) -> None:
    """``--stationary-updates``: ZUPT + ZARU whenever the data show the vehicle at rest."""
    parser.add_argument("--stationary-updates", action="store_true",
                        help="ZUPT + ZARU whenever the IMU and GNSS show the vehicle at rest "
                             "(harness/nav/constraints.py; docs/constraints.md)")


def add_adaptive_flag(parser) -> None:
    """``--adaptive`` (fly and process): innovation-based adaptive R and IMU noise
    (harness.nav.adaptive); off unless given."""
    parser.add_argument("--adaptive", action="store_true",
                        help="adapt R per measurement kind and the IMU white noise from a "
                             "sliding window of innovations (bounded, logged; "
                             "docs/real_data.md); off by default")


def adaptive_options(args):
    """AdaptiveOptions when ``--adaptive`` was given, else None."""
    if not getattr(args, "adaptive", False):
        return None
    from harness.nav.adaptive import AdaptiveOptions

    return AdaptiveOptions()
