"""``mphub compare A B [C...]``: racing lines of one track side by side.

Reads two or more ``racing_line.json`` files (``mphub.racing_line/2`` or ``/1``) of the same track, and
writes ``compare.json``, ``summary.json`` and three plots (time delta to the first line over
distance, speed and lateral-offset overlays) into ``--out`` as one set; prints the lap times and
the table of where the time goes (corners, braking zones, straights of the first line).

Refused before any work (exit 2, one line naming the files): lines of different tracks (another
centre line, the same one driven the other way round or from another start line, whatever the
names say), two lines under one label, and a line whose solve did not converge, unless
``--allow-unconverged`` (then it is marked UNCONVERGED in the printed table and has
``"converged": false`` in the JSON). Exit status 0 done, 2 bad input.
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
    parser.add_argument("--allow-unconverged", action="store_true",
                        help="compare a line whose solve did not converge (marked as such in the table and the JSON)")


def _line_file(text: str) -> Path:
    p = Path(text)
    if p.is_dir() and (p / "racing_line.json").is_file():
        p = p / "racing_line.json"
    return input_file(p, "racing line")


def _check_labels(given) -> None:
    for lb in given:
        if not lb.strip():
            raise UsageError("--labels: a label is empty; name each line")
    twice = sorted({lb for lb in given if given.count(lb) > 1})
    if twice:
        raise UsageError(f"--labels: {twice[0]!r} is given twice; give each line its own label")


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


def _records(args):
    """The lines' records, checked: readable, converged (or allowed), of one track."""
    from ocp.studies.compare import TrackMismatch, check_same_track, load_line_record
    from ocp.formats.racing_line import RacingLineError
    records = []
    for text in args.lines:
        path = _line_file(text)
        try:
            records.append(load_line_record(path))
        except (RacingLineError, OSError) as exc:
            raise UsageError(str(exc)) from None
    for r in records:
        if not r.converged and not args.allow_unconverged:
            raise UsageError(f"{r.path} is not a converged lap (status {r.status}); its lap time means nothing "
                             f"(compare it anyway with --allow-unconverged, marked as unconverged)")
    try:
        check_same_track(records)
    except TrackMismatch as exc:
        raise UsageError(str(exc)) from None
    return records


def run(args) -> int:
    """Check every input, compare, write the files, print the table."""
    from dataclasses import replace

    from mphub_sym.atomic import StagingFolder
    from ocp.studies.compare import COMPARE_FILES, SUMMARY_SCHEMA, compare_lines, write_comparison

    if len(args.lines) < 2:
        raise UsageError("name at least two racing_line.json files to compare")
    if args.labels is not None:
        if len(args.labels) != len(args.lines):
            raise UsageError(f"--labels: {len(args.labels)} labels for {len(args.lines)} lines")
        _check_labels(args.labels)
    out = output_folder(args.out, kinds=(SUMMARY_SCHEMA,), names=COMPARE_FILES)
    records = _records(args)
    records = [replace(r, label=lb) for r, lb in zip(records, _labels(records, args.labels))]
    cmp = compare_lines(records, allow_unconverged=args.allow_unconverged)
    with StagingFolder(out, kind=SUMMARY_SCHEMA, names=COMPARE_FILES) as staging:
        written = write_comparison(cmp, staging.path, plots=not args.no_plots)
        staging.commit()
    say(f"mphub compare: track {cmp.track} ({cmp.length_m:.0f} m), reference {cmp.labels[0]}")
    for r in cmp.records:
        note = "" if r.converged else f"  UNCONVERGED ({r.status})"
        say(f"  {r.label:30s} lap {r.line.lap_time_s:9.3f} s  "
            f"{r.line.lap_time_s - cmp.records[0].line.lap_time_s:+8.3f} s  ({r.path}){note}")
    say("where the time goes (segments of the reference line):")
    for row in cmp.table_lines():
        say("  " + row)
    say(f"wrote {', '.join(sorted(written))} to {out}" + (" (no plots: --no-plots)" if args.no_plots else ""))
    return EXIT_OK
