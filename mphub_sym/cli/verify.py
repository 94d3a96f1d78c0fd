"""``mphub verify``: the layer-1 verification table (every model against its reference)."""
from __future__ import annotations

import json

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")


def run(args) -> int:
    """Print every row; exit status 1 if any row fails."""
    from dataclasses import asdict

    from mphub_sym import verify
    rows = verify.run_all()
    if args.json:
        print(json.dumps([asdict(r) for r in rows], indent=2))
    else:
        print(verify.format_table(rows))
        print(f"\n{sum(r.passed for r in rows)} of {len(rows)} checks pass")
    return 0 if all(r.passed for r in rows) else 1
