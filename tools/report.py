"""``hil report``: RMSE against the original command, figures and a text summary."""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path

EPILOG = """\
examples:
  hil report adaptive.mcap                       # summary + 3 PNGs next to the file
  hil report mrs.mcap adaptive.mcap --figures out/ --force
  hil report demo-a.mcap --no-figures
  hil report run.mcap --json --no-figures        # one JSON document on stdout

Over a link, a line gives the link's health: the share of ticks whose telemetry was
fresh, missing and late telemetry, duplicates, bad frames, overruns, recorder drops.

Figures: <name>-response.png (command vs response, ground truth when simulated),
<name>-alpha.png (alpha_A, alpha_B), <name>-estimates.png (M, D, K, H over time).
With several runs, the response figure of the first also shows the others.
"""


def add_subparser(subparsers) -> None:
    from hil.argtypes import output_dir

    p = subparsers.add_parser(
        "report", help="RMSE, figures and a summary of demonstration/run files",
        description="Recompute the RMSE of each file against its original command (measured "
                    "and, for simulated runs, ground truth), write figures, print a summary.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="+", type=Path, metavar="FILE", help="recordings (.mcap)")
    p.add_argument("--figures", type=output_dir, metavar="DIR",
                   help="directory for the PNG figures (default: beside each file)")
    p.add_argument("--no-figures", action="store_true", help="print the summary only")
    p.add_argument("--force", action="store_true", help="overwrite existing figures")
    p.add_argument("--json", action="store_true",
                   help="print one JSON document (every file's figures) instead of the text")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.recording import TruncatedRecordingWarning, read_recording
    from hil.recording.analysis import (
        link_health,
        link_health_text,
        recording_quantity,
        report_text,
        rmse_summary,
        storedrmse,
        write_figures,
    )

    recs = []
    for path in args.files:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", TruncatedRecordingWarning)
            rec = read_recording(path)
        for w in caught:
            print(f"warning: {w.message}", file=sys.stderr)
        recs.append(rec)
    rows = []
    docs = []
    for rec in recs:
        q = recording_quantity(rec)
        stats = rmse_summary(rec.samples, q)
        health = link_health(rec.summary)
        if not args.json:
            print(report_text(rec, stats, rec.summary))
            if health is not None:
                print("  " + link_health_text(health))
        rows.append((rec, stats))
        figures = []
        if not args.no_figures:
            others = [r for r in recs if r is not rec] if rec is recs[0] else []
            out_dir = args.figures or rec.path.parent
            figures = write_figures(rec, out_dir, force=args.force, compare=others)
            if not args.json:
                for p in figures:
                    print(f"  figure: {p}")
        docs.append(_file_doc(rec, stats, storedrmse(rec.summary, q), health, figures))
    if args.json:
        print(json.dumps(_finite({"files": docs}), indent=2, default=_jsonable))
    elif len(rows) > 1:
        print(comparison_table(rows))
    return 0


def _file_doc(rec, stats: dict, stored: float | None, health: dict | None, figures) -> dict:
    md = rec.metadata
    return {
        "path": str(rec.path),
        "kind": rec.kind,
        "mode": md.get("mode"),
        "sample": md.get("sample"),
        "link": md.get("link"),
        "simulated": md.get("simulated"),
        "rate_hz": rec.rate_hz,
        "n_samples": rec.n_samples,
        "duration_s": rec.duration_s,
        "stop_reason": rec.stop_reason,
        "stop_detail": (rec.summary or {}).get("stop_detail"),
        "truncated": bool(rec.truncated),
        "rmse": stats,
        "rmse_stored": stored,
        "link_health": health,
        "figures": [str(p) for p in figures],
    }


def _finite(obj):
    """NaN and infinities as null: strict JSON has no such numbers."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _jsonable(obj):
    """numpy scalars and NaN-free floats for json.dumps."""
    if hasattr(obj, "item"):
        return obj.item()
    return str(obj)


def comparison_table(rows) -> str:
    lines = ["", f"{'file':<28} {'mode':<9} {'sample':<14} {'RMSE measured':>14} {'RMSE truth':>11}"]
    for rec, s in rows:
        truth = f"{s['rmse_true']:.5f}" if "rmse_true" in s else "-"
        lines.append(f"{rec.path.name:<28} {str(rec.metadata.get('mode')):<9} "
                     f"{str(rec.sample):<14} {s['rmse_measured']:>10.5f} {s['unit']:<3} {truth:>11}")
    return "\n".join(lines)
