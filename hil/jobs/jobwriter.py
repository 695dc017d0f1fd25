"""The writer capture and replay hand to the recorder: RunWriter plus reference columns.

Every file carries the command the run is judged against, per sample, so the report
needs nothing but the file: ``ref_position_rad`` and ``ref_force_nm`` (for a capture,
its own command; for a replay, the original command of demonstration A). The writer
adds them by sample time, so it works on whatever records the runtime or the direct
simulation produces. It also feeds the live progress line, outside the control loop.
"""

from __future__ import annotations

import numpy as np

from hil.jobs.progress import LiveProgress
from hil.recording.mcap_writer import RunWriter

REF_FIELDS = [("ref_position_rad", "f8"), ("ref_force_nm", "f8")]


class JobWriter(RunWriter):
    """RunWriter whose records gain the reference command (by ``t_s``) and drive progress."""

    def __init__(self, path, *, kind: str, metadata: dict, channels: np.dtype,
                 units: dict[str, str], reference_position_rad: np.ndarray,
                 reference_force_nm: np.ndarray, progress: LiveProgress | None = None,
                 force: bool = False, **kw):
        base = np.dtype(channels)
        full = np.dtype(base.descr + [f for f in REF_FIELDS if f[0] not in base.names])
        units = {**units, "ref_position_rad": "rad", "ref_force_nm": "N m"}
        super().__init__(path, kind=kind, metadata=metadata, channels=full, units=units,
                         force=force, **kw)
        self.base_dtype = base
        self.ref_x = np.ascontiguousarray(reference_position_rad, dtype=np.float64)
        self.ref_f = np.ascontiguousarray(reference_force_nm, dtype=np.float64)
        self.progress = progress

    def write_block(self, records: np.ndarray) -> None:
        if self.progress is not None:
            self.progress.update(records)
        super().write_block(self.with_reference(records))

    def with_reference(self, records: np.ndarray) -> np.ndarray:
        """``records`` in the file's layout: its columns plus the reference command at each t_s."""
        if records.dtype == self.dtype:
            return records
        out = np.zeros(len(records), self.dtype)
        for name in records.dtype.names:
            if name in self.dtype.names:
                out[name] = records[name]
        idx = np.clip(np.rint(records["t_s"] * self.rate_hz).astype(np.int64), 0,
                      len(self.ref_x) - 1)
        out["ref_position_rad"] = self.ref_x[idx]
        out["ref_force_nm"] = self.ref_f[idx]
        return out

    def close(self, stop_reason: str, summary: dict | None = None) -> None:
        if self.progress is not None:
            self.progress.close()
        super().close(stop_reason, summary)
