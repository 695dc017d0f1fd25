"""Are two ``hil reproduce --out`` directories the same results? (a speed change must not move any)

Compares results.json without its timing (and without the samples file's path, which
names the checkout), summary.md without its wall-time line, and every .npz and .png
byte for byte. Prints one line per file and exits 1 if anything differs.

Run: .venv/bin/python bench/same_results.py OUT_BEFORE OUT_AFTER
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from hil.errors import UsageError
from hil.experiments.study_cli import run_study


def _results(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
        if not isinstance(doc, dict) or not isinstance(doc.get("rate_sweep", []), list):
            raise ValueError("not an object with the results' fields")
    except (ValueError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: not a results.json of hil reproduce ({exc})") from None
    doc.pop("timing", None)
    for run in [doc, *doc.get("rate_sweep", [])]:
        run.pop("timing", None)
        run.get("meta", {}).pop("samples_file", None)
    return doc


def _summary(path: Path) -> list[str]:
    lines = [line for line in path.read_text().splitlines() if not line.startswith("Wall time")]
    return [re.sub(r"samples \S+\.toml", "samples FILE", line) for line in lines]


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    a, b = (Path(x) for x in argv)
    for d in (a, b):
        if not (d / "results.json").is_file():
            raise UsageError(f"{d}: not a hil reproduce --out directory (no results.json)")
    same = True
    ra, rb = _results(a / "results.json"), _results(b / "results.json")
    ok = ra == rb
    n = len(ra.get("trials", []))
    print(f"results.json (all but timing): {'same' if ok else 'DIFFERENT'} ({n} trials)")
    same &= ok
    ok = _summary(a / "summary.md") == _summary(b / "summary.md")
    print(f"summary.md (all but wall time and the samples path): {'same' if ok else 'DIFFERENT'}")
    same &= ok
    for fa in sorted([*a.glob("*.npz"), *a.glob("*.png")]):
        fb = b / fa.name
        ok = fb.exists() and fa.read_bytes() == fb.read_bytes()
        print(f"{fa.name}: {'same bytes' if ok else 'DIFFERENT'}")
        same &= ok
    missing = sorted({f.name for f in b.iterdir()} - {f.name for f in a.iterdir()})
    if missing:
        print(f"only in {b}: {', '.join(missing)}")
        same = False
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(run_study(lambda: main(sys.argv[1:])))
