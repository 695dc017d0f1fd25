"""Mutation check: plant each mutant of tests/mutation/mutants.py, one at a time, and
require the tests named for it to fail.

    python tests/mutation/check.py            # every mutant
    python tests/mutation/check.py --ci       # the CI subset (also run from pytest)
    python tests/mutation/check.py NAME ...   # the named mutants
    python tests/mutation/check.py --list

Why a script of our own and not mutmut or cosmic-ray: both generate their own mutants
(hundreds per file, most equivalent or in code no test claims to cover) and run them
in place or through their own import hooks; neither knows that a numba function must
be recompiled with a fresh cache, so on this code base they would test the stale
compiled functions the issue is about. Here the list is short, chosen, reviewed, and
each mutant names the tests meant to catch it.

How: the working tree (without .git, .venv, caches) is copied once to a temporary
directory; each mutant is written into the copy (the snippet must occur exactly once,
else the check stops with an error naming the mutant), pytest runs the mutant's
tests there with ``-x`` in a fresh interpreter whose ``PYTHONPATH`` is the copy and
whose ``NUMBA_CACHE_DIR`` is a new empty directory (or, for ``warm`` mutants, the
base warmed by the unmutated baseline run), and the file is restored. Exit code 1
from pytest is "caught"; 0 is "survived"; anything else (collection error, timeout)
is an error of the check. A baseline run of the same tests, unmutated, must pass
first. Exit status: 0 if every mutant was caught, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mutants import MUTANTS, Mutant  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
IGNORE = shutil.ignore_patterns(".git", ".venv", "__pycache__", ".pytest_cache", "*.egg-info", ".ruff_cache",
                                "*.mcap", "*.raw")


class CheckError(Exception):
    """The check itself cannot run as written (a snippet not found once, a baseline failure)."""


def apply(mutant: Mutant, tree: Path) -> str:
    """Write the mutant into ``tree``; returns the original text of the file."""
    path = tree / mutant.file
    if not path.is_file():
        raise CheckError(f"mutant {mutant.name}: {mutant.file} does not exist (update the mutant)")
    text = path.read_text()
    n = text.count(mutant.original)
    if n != 1:
        raise CheckError(f"mutant {mutant.name}: snippet {mutant.original!r} found {n} times in "
                         f"{mutant.file}, expected exactly once (update the mutant)")
    path.write_text(text.replace(mutant.original, mutant.replacement))
    return text


def check_snippets(mutants: tuple[Mutant, ...] = MUTANTS, tree: Path = ROOT) -> None:
    """Every mutant applies to ``tree`` exactly once (nothing written)."""
    names = [m.name for m in mutants]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise CheckError(f"duplicate mutant names: {sorted(dup)}")
    for m in mutants:
        text = (tree / m.file).read_text() if (tree / m.file).is_file() else None
        if text is None:
            raise CheckError(f"mutant {m.name}: {m.file} does not exist (update the mutant)")
        n = text.count(m.original)
        if n != 1:
            raise CheckError(f"mutant {m.name}: snippet {m.original!r} found {n} times in {m.file}, "
                             f"expected exactly once (update the mutant)")
        if m.original == m.replacement:
            raise CheckError(f"mutant {m.name}: replacement equals the original")
        for t in m.tests:
            if not (tree / t).is_file():
                raise CheckError(f"mutant {m.name}: test file {t} does not exist")


def run_tests(tree: Path, tests: tuple[str, ...], cache_dir: Path, timeout_s: float) -> tuple[int, float, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    env["PYTHONPATH"] = str(tree)
    env["NUMBA_CACHE_DIR"] = str(cache_dir)
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-m", "", *tests]
    t0 = time.monotonic()
    try:
        proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return -1, time.monotonic() - t0, f"timed out after {timeout_s:g} s"
    tail = (proc.stdout.strip().splitlines() or [""])[-1]
    return proc.returncode, time.monotonic() - t0, tail


def _verify_copy_is_imported(tree: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", "import hil, firmware_protocol; print(hil.__file__); "
                          "print(firmware_protocol.__file__)"], cwd=tree, env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    for f in out:
        if not Path(f).resolve().is_relative_to(tree.resolve()):
            raise CheckError(f"the copy is not what runs: {f} imported instead of the copy in {tree}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", help="mutants to run (default: all)")
    ap.add_argument("--ci", action="store_true", help="only the CI subset")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per pytest run")
    ap.add_argument("--keep", action="store_true", help="keep the temporary tree")
    args = ap.parse_args(argv)

    check_snippets()
    chosen = [m for m in MUTANTS if (not args.ci or m.ci) and (not args.names or m.name in args.names)]
    unknown = set(args.names) - {m.name for m in MUTANTS}
    if unknown:
        print(f"error: unknown mutants: {', '.join(sorted(unknown))}", file=sys.stderr)
        return 2
    if args.list:
        for m in chosen:
            print(f"{m.name:40s} {m.file:32s} {'warm ' if m.warm else ''}{'ci ' if m.ci else ''}{m.why}")
        return 0

    work = Path(tempfile.mkdtemp(prefix="hil-mutation-"))
    tree = work / "tree"
    shutil.copytree(ROOT, tree, ignore=IGNORE)
    t_start = time.monotonic()
    survived: list[str] = []
    try:
        _verify_copy_is_imported(tree)
        warm_base = work / "cache-warm"
        union = tuple(sorted({t for m in chosen for t in m.tests}))
        rc, dt, tail = run_tests(tree, union, warm_base, args.timeout)
        print(f"baseline (unmutated, {len(union)} files): rc {rc} in {dt:.0f} s: {tail}", flush=True)
        if rc != 0:
            raise CheckError("the baseline run fails: fix the suite before checking mutants")
        for i, m in enumerate(chosen):
            original = apply(m, tree)
            try:
                cache = warm_base if m.warm else work / f"cache-{i}"
                rc, dt, tail = run_tests(tree, m.tests, cache, args.timeout)
            finally:
                (tree / m.file).write_text(original)
                if not m.warm:
                    shutil.rmtree(work / f"cache-{i}", ignore_errors=True)
            verdict = {1: "caught", 0: "SURVIVED"}.get(rc, f"ERROR rc={rc}")
            print(f"{verdict:9s} {m.name:40s} {dt:5.0f} s  {tail}", flush=True)
            if rc == 0:
                survived.append(m.name)
            elif rc != 1:
                raise CheckError(f"mutant {m.name}: pytest ended with {rc} ({tail}), not a test failure")
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    total = time.monotonic() - t_start
    caught = len(chosen) - len(survived)
    print(f"{caught}/{len(chosen)} mutants caught in {total:.0f} s" +
          (f"; survived: {', '.join(survived)}" if survived else ""))
    return 0 if not survived else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except CheckError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
