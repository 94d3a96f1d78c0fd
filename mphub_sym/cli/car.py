"""``mphub car``: a car's parameters as a complete, commented TOML file to edit."""
from __future__ import annotations

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    from mphub_sym.params import CAR_NAMES
    parser.add_argument("--show", type=_car_name, default="seed", metavar="NAME",
                        help=f"the car to print: {', '.join(CAR_NAMES)}, in any case (default seed)")


def _car_name(text: str) -> str:
    """A named car in any case, or argparse's one-line refusal (exit 2)."""
    import argparse
    from mphub_sym.params import CAR_NAMES, named_car
    if named_car(text) is None:
        raise argparse.ArgumentTypeError(f"unknown car {text!r}: choose one of {', '.join(CAR_NAMES)}")
    return named_car(text)


def run(args) -> int:
    from mphub_sym.params import car_toml
    print(car_toml(args.show), end="")
    return 0
