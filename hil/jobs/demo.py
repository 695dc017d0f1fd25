"""The main job as files: capture on A and B, replay on C with MRS (A, B) and adaptively.

What ``hil demo`` can run to leave behind the same MCAP files and figures a bench
session does (simulated bench by default). Returns the comparison computed from the
files themselves.

With ``cycle`` the demonstrations are grasp cycles that let go of the object
(hil.control.commands.GraspCycle), replayed with MRS and adaptively like the
continuous ones; ``estimator`` ("paper", "contact") overrides the gains file's
estimator.method for every run (docs/transitions.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hil.control.commands import GraspCycle
from hil.jobs.jobs import BenchSpec, JobOutcome, capture, replay
from hil.recording.analysis import recording_quantity, rmse_summary, write_figures
from hil.recording.reader import read_recording


@dataclass
class DemoResult:
    outcomes: dict[str, JobOutcome]     # "A", "B", "mrs-a", "mrs-b", "adaptive"
    rmse: dict[str, dict]               # run name -> rmse_summary recomputed from its file
    figures: list[Path]

    def table(self) -> str:
        q = next(iter(self.rmse.values()))
        lines = [f"{'run':<10} {'file':<16} {'RMSE measured':>14} {'RMSE truth':>11}  ({q['unit']})"]
        for name in [n for n in ("mrs-a", "mrs-b", "adaptive") if n in self.rmse]:
            s = self.rmse[name]
            truth = f"{s['rmse_true']:.5f}" if "rmse_true" in s else "-"
            lines.append(f"{name:<10} {self.outcomes[name].path.name:<16} "
                         f"{s['rmse_measured']:>14.5f} {truth:>11}")
        return "\n".join(lines)


def run_demo(out_dir: str | Path, *, a: str, b: str, c: str, experiment: str = "position",
             rate_hz: float = 2000.0, duration_s: float = 10.0, seed: int = 1,
             link: str | None = None, force: bool = False, progress: bool | None = None,
             figures: bool = True, cycle: bool = False, **spec_kw) -> DemoResult:
    """Capture on ``a`` and ``b``, replay on ``c``; files and figures in ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    def spec(sample: str, s: int) -> BenchSpec:
        return BenchSpec(link=link, sample=sample, seed=s, **spec_kw)

    res: dict[str, JobOutcome] = {}
    gc = GraspCycle() if cycle else None
    res["A"] = capture(out / "demo-a.mcap", mode=experiment, spec=spec(a, seed),
                       rate_hz=rate_hz, duration_s=duration_s, force=force, progress=progress, cycle=gc)
    res["B"] = capture(out / "demo-b.mcap", mode=experiment, spec=spec(b, seed + 1),
                       rate_hz=rate_hz, duration_s=duration_s, force=force, progress=progress, cycle=gc)
    demos = {"mrs-a": [res["A"].path], "mrs-b": [res["B"].path], "adaptive": [res["A"].path, res["B"].path]}
    for name, paths in demos.items():
        res[name] = replay(out / f"{name}.mcap", paths, spec=spec(c, seed + 10), force=force,
                           progress=progress)
    recs = {name: read_recording(res[name].path) for name in demos}
    rmse = {name: rmse_summary(r.samples, recording_quantity(r)) for name, r in recs.items()}
    figs: list[Path] = []
    if figures:
        main, *others = [recs[n] for n in ("adaptive", "mrs-a", "mrs-b")]
        figs = write_figures(main, out, force=force, compare=others)
    return DemoResult(res, rmse, figs)
