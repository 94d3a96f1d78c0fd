"""``mphub car``: a car's parameters as a complete, commented TOML file to edit."""
from __future__ import annotations

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    from mphub_sym.params import CAR_NAMES
    parser.add_argument("--show", choices=CAR_NAMES, default="seed", metavar="NAME",
                        help=f"the car to print: {', '.join(CAR_NAMES)} (default seed)")


def run(args) -> int:
    from mphub_sym.params import car_toml
    print(car_toml(args.show), end="")
    return 0
