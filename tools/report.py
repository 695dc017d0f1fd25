"""``hil report``: RMSE against the original command, figures and a text summary."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

EPILOG = """\
examples:
  hil report adaptive.mcap                       # summary + 3 PNGs next to the file
  hil report mrs.mcap adaptive.mcap --figures out/ --force
  hil report demo-a.mcap --no-figures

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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.recording import TruncatedRecordingWarning, read_recording
    from hil.recording.analysis import recording_quantity, report_text, rmse_summary, write_figures

    recs = []
    for path in args.files:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", TruncatedRecordingWarning)
            rec = read_recording(path)
        for w in caught:
            print(f"warning: {w.message}", file=sys.stderr)
        recs.append(rec)
    rows = []
    for rec in recs:
        stats = rmse_summary(rec.samples, recording_quantity(rec))
        print(report_text(rec, stats, rec.summary))
        rows.append((rec, stats))
        if not args.no_figures:
            others = [r for r in recs if r is not rec] if rec is recs[0] else []
            out_dir = args.figures or rec.path.parent
            for p in write_figures(rec, out_dir, force=args.force, compare=others):
                print(f"  figure: {p}")
    if len(rows) > 1:
        print(comparison_table(rows))
    return 0


def comparison_table(rows) -> str:
    lines = ["", f"{'file':<28} {'mode':<9} {'sample':<14} {'RMSE measured':>14} {'RMSE truth':>11}"]
    for rec, s in rows:
        truth = f"{s['rmse_true']:.5f}" if "rmse_true" in s else "-"
        lines.append(f"{rec.path.name:<28} {str(rec.metadata.get('mode')):<9} "
                     f"{str(rec.sample):<14} {s['rmse_measured']:>10.5f} {s['unit']:<3} {truth:>11}")
    return "\n".join(lines)
