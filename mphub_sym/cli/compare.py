"""``mphub compare A B [C...]``: racing lines of one track side by side.

Reads two or more ``racing_line.json`` files (``mphub.racing_line/2`` or ``/1``) of the same track (other
tracks are refused, naming the files), and writes ``compare.json``, ``summary.json`` and three
plots (time delta to the first line over distance, speed and lateral-offset overlays) into
``--out`` as one set; prints the lap times and the table of where the time goes (corners, braking
zones, straights of the first line). Exit status 0 done, 2 bad input.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from .rules import EXIT_OK, UsageError, input_file, output_folder, say

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mphub compare``."""
    parser.add_argument("lines", nargs="+", metavar="RACING_LINE_JSON",
                        help="racing_line.json files (or result folders holding one) of one track; the first is "
                             "the reference")
    parser.add_argument("--labels", nargs="+", default=None, metavar="LABEL",
                        help="a name per line (default: the car's name, made unique with the folder's)")
    parser.add_argument("--out", default="compare_out", help="output folder (default compare_out)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def _line_file(text: str) -> Path:
    p = Path(text)
    if p.is_dir() and (p / "racing_line.json").is_file():
        p = p / "racing_line.json"
    return input_file(p, "racing line")


def _labels(records, given) -> list[str]:
    if given is not None:
        return list(given)
    names = [r.car for r in records]
    out = []
    for r, name in zip(records, names):
        if names.count(name) > 1:
            name = f"{name} ({Path(r.path).resolve().parent.name})"
        out.append(name)
    if len(set(out)) < len(out):
        out = [f"{name} #{i + 1}" for i, name in enumerate(out)]
    return out


def run(args) -> int:
    """Check every input, compare, write the files, print the table."""
    from dataclasses import replace

    from mphub_sym.atomic import StagingFolder
    from ocp.compare import TrackMismatch, check_same_track, compare_lines, load_line_record, write_comparison
    from ocp.racing_line import RacingLineError

    if len(args.lines) < 2:
        raise UsageError("name at least two racing_line.json files to compare")
    if args.labels is not None and len(args.labels) != len(args.lines):
        raise UsageError(f"--labels: {len(args.labels)} labels for {len(args.lines)} lines")
    out = output_folder(args.out, kinds=("mphub.compare_summary/1",))
    records = []
    for text in args.lines:
        path = _line_file(text)
        try:
            records.append(load_line_record(path))
        except (RacingLineError, OSError) as exc:
            raise UsageError(str(exc)) from None
    try:
        check_same_track(records)
    except TrackMismatch as exc:
        raise UsageError(str(exc)) from None
    records = [replace(r, label=lb) for r, lb in zip(records, _labels(records, args.labels))]
    cmp = compare_lines(records)
    with StagingFolder(out) as staging:
        written = write_comparison(cmp, staging.path, plots=not args.no_plots)
        staging.commit()
    say(f"mphub compare: track {cmp.track} ({cmp.length_m:.0f} m), reference {cmp.labels[0]}")
    for r in cmp.records:
        say(f"  {r.label:30s} lap {r.line.lap_time_s:9.3f} s  "
            f"{r.line.lap_time_s - cmp.records[0].line.lap_time_s:+8.3f} s  ({r.path})")
    say("where the time goes (segments of the reference line):")
    for row in cmp.table_lines():
        say("  " + row)
    say(f"wrote {', '.join(sorted(written))} to {out}")
    return EXIT_OK
