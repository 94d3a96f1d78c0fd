"""``mphub tracks``: the circuits shipped with the package (``ocp.formats.circuits``), by name."""
from __future__ import annotations

import json

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print the list as JSON")


def run(args) -> int:
    from ocp.formats.circuits import circuits
    from ocp.formats.default_circuit import default_track
    rows = [{"name": "default", "length_m": round(default_track().length, 1), "corners": None,
             "options": "", "source": "designed for mphub-sym (embedded, carries the viaduct)"}]
    for c in circuits().values():
        opts = [o for o, on in (("allow_crossings", c.allow_crossings), ("clip_inner_width", c.clip_inner_width)) if on]
        rows.append({"name": c.name, "length_m": c.length_m, "corners": c.corners, "options": ", ".join(opts),
                     "source": c.source.split(",")[0]})
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"{'name':<18} {'length':>9} {'corners':>7}  {'loaded with':<17} source")
    for r in rows:
        corners = "-" if r["corners"] is None else str(r["corners"])
        print(f"{r['name']:<18} {r['length_m'] / 1000:>7.2f} km {corners:>7}  {r['options'] or '-':<17} {r['source']}")
    print(f"\n{len(rows) - 1} circuits (LGPL-3.0, see ocp/formats/track_data/README.md) and the default circuit; "
          "use one with --track NAME (any case)")
    return 0
