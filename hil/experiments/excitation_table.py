"""Excitation scale against estimation error, tracking and reduction (docs/excitation.md).

For each scale of the eq. (8) amplitude, runs the whole reproduction on Table 2 and
on a randomized set (hil.experiments.randomized) and reports, per experiment, over
the proposed trials: the error of the estimated K against the true tangent and of D
against the true damping 0.2 s after contact (median and worst |error|), the mean
proposed RMSE, the reduction against MRS and the success rate.

Run (about 10 minutes on two idle cores)::

    .venv/bin/python -m hil.experiments.excitation_table --out docs/figures
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import tomli_w

from hil.argtypes import OneLineParser, finite_float, float_list, int_range, output_dir
from hil.control.config import load_gains
from hil.errors import UsageError
from hil.experiments.randomized import draw_rows, run_randomized
from hil.experiments.reproduce import ReproduceConfig, run
from hil.experiments.results import Results
from hil.experiments.study_cli import SEED_MAX, run_study

SCALES = (0.0, 0.001, 0.003, 0.01, 0.03)


def _gains_file(scale: float, folder: Path) -> Path:
    g = load_gains()
    g = g.model_copy(update={"excitation": g.excitation.model_copy(update={"scale": scale})})
    path = folder / f"gains_scale_{scale:g}.toml"
    path.write_text(tomli_w.dumps(g.model_dump()))
    return path


def _abs(values) -> np.ndarray:
    return np.abs(np.asarray([v for v in values if v is not None], dtype=float))


def figures(results: list[Results], experiment: str) -> dict:
    prop = [t for r in results for t in r.trials if t.experiment == experiment and t.method == "proposed"]
    k, d = _abs(t.k_error_at_0_2s for t in prop), _abs(t.d_error_at_0_2s for t in prop)
    red = [r.overall(experiment, "truth")["reduction"] for r in results]
    return {
        "k_error_median": float(np.median(k)) if len(k) else None, "k_error_worst": float(k.max()) if len(k) else None,
        "k_within_5pct": float(np.mean(k <= 0.05)) if len(k) else None,
        "d_error_median": float(np.median(d)) if len(d) else None, "d_error_worst": float(d.max()) if len(d) else None,
        "rmse_proposed_mean": float(np.mean([t.rmse_true for t in prop])),
        "reduction_median": float(np.median(red)), "reduction_worst": float(min(red)),
        "success_proposed": float(np.mean([not t.failed for t in prop])),
        "n_proposed": len(prop),
    }


def study(scales=SCALES, random_rows: int = 4, sample_seed: int = 1, rate_hz: float = 10_000.0,
          duration_s: float = 10.0, work: Path | None = None) -> list[dict]:
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(work or tmp)
        rows = draw_rows(random_rows, sample_seed) if random_rows else []
        for scale in scales:
            cfg = ReproduceConfig(gains_path=_gains_file(scale, Path(tmp)), rate_hz=rate_hz, duration_s=duration_s)
            table2 = [run(cfg)]
            rand = [rr.results for rr in run_randomized(cfg, rows, folder / f"scale_{scale:g}", sample_seed)]
            for e in ("position", "force"):
                out.append({"scale": scale, "experiment": e, "set": "table2", **figures(table2, e)})
                if rand:
                    out.append({"scale": scale, "experiment": e, "set": f"random {random_rows} rows",
                                **figures(rand, e)})
            print(f"scale {scale:g} done", flush=True)
    return out


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}"


def _red(x) -> str:
    return "n/a" if x is None else f"{-100 * x:+.1f}%"


def markdown(rows: list[dict]) -> str:
    head = ("| scale | experiment | set | K err median / worst % | K within 5% | D err median / worst % | "
            "proposed RMSE | reduction median / worst | success |\n" + "| --- " * 9 + "|")
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['scale']:g} | {r['experiment']} | {r['set']} | {_pct(r['k_error_median'])} / "
            f"{_pct(r['k_error_worst'])} | {_pct(r['k_within_5pct'])}% | {_pct(r['d_error_median'])} / "
            f"{_pct(r['d_error_worst'])} | {r['rmse_proposed_mean']:.4f} | {_red(r['reduction_median'])} / "
            f"{_red(r['reduction_worst'])} | {_pct(r['success_proposed'])}% |")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="python -m hil.experiments.excitation_table", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=output_dir, default=Path("docs/figures"))
    ap.add_argument("--scales", type=float_list(0, 1), default=list(SCALES),
                    help="excitation scales (times eq. 8's amplitude), comma-separated, each 0..1")
    ap.add_argument("--random-rows", type=int_range(0, 1000), default=4)
    ap.add_argument("--sample-seed", type=int_range(0, SEED_MAX), default=1)
    ap.add_argument("--rate-hz", type=finite_float(100, 100_000), default=10_000.0)
    ap.add_argument("--duration-s", type=finite_float(0, 600, lo_open=True), default=10.0)
    ap.add_argument("--from-json", type=Path, default=None, help="only rewrite the table from an earlier run")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_study(lambda: _run(args))


def read_rows(path: Path) -> list[dict]:
    """The rows of an earlier run's excitation_table.json; a file of another kind is one UsageError."""
    try:
        rows = json.loads(path.read_text())
        markdown(rows)   # every field the table needs, of the right kind
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise UsageError(f"{path}: not an excitation_table.json of this study ({type(exc).__name__}: {exc})") from None
    return rows


def _run(args: argparse.Namespace) -> None:
    if args.from_json:
        print(markdown(read_rows(args.from_json)))
        return
    rows = study(args.scales, args.random_rows, args.sample_seed, args.rate_hz, args.duration_s)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "excitation_table.json").write_text(json.dumps(rows, indent=1))
    text = markdown(rows)
    (args.out / "excitation_table.md").write_text(text)
    print(text)


if __name__ == "__main__":
    sys.exit(main())
