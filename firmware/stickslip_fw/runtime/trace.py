"""Per-tick trace CSV (design contract): one row per wheel per tick.

Columns: ``t`` [s], ``wheel`` (1..6), ``omega`` [rad/s, as the controller saw
it], ``alpha_hat`` [rad/s^2], ``state`` (2/3 for traction wheels, empty for PID
wheels), ``torque`` [Nm commanded that tick]. Simulated traces add plant truth:
``slip_velocity`` [m/s], ``traction`` [N], ``normal_force`` [N], ``mu_s_n`` and
``mu_k_n`` [N], and the plant's own running integrals at its step, ``slip_distance`` [m]
and ``contact_work`` [J dissipated at the contact] (what the run's summary totals); robot
plants (with a body) add ``body_x``, ``body_z`` [m] and ``body_pitch`` [rad] on every row.
Simulated traces of a run with a selfcal traction wheel add, after the plant truth and before
the body, ``friction_s`` and ``friction_k`` [Nm]: the wheel's friction estimates (~ static
and kinetic friction x N x r; 0 for a wheel without them), to compare with ``mu_s_n`` and
``mu_k_n`` x r.
Floats are written with 9 significant digits, so the same run gives byte-identical files.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from pathlib import Path

CONTROLLER_COLUMNS = ("t", "wheel", "omega", "alpha_hat", "state", "torque")
PLANT_COLUMNS = ("slip_velocity", "traction", "normal_force", "mu_s_n", "mu_k_n", "slip_distance",
                 "contact_work")
SIM_COLUMNS = CONTROLLER_COLUMNS + PLANT_COLUMNS
ESTIMATE_COLUMNS = ("friction_s", "friction_k")
BODY_COLUMNS = ("body_x", "body_z", "body_pitch")
ROBOT_COLUMNS = SIM_COLUMNS + BODY_COLUMNS


def fmt_value(v: object) -> str:
    """A trace cell: empty for None, floats with 9 significant digits."""
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.9g}"
    return str(v)


def write_trace(path: str | Path, columns: Sequence[str], rows: Iterable[Sequence[object]],
                *, force: bool = True) -> int:
    """Write a trace CSV atomically (:class:`~stickslip_fw.files.AtomicFile`); returns
    the row count. ``force`` (default, as before): replace an existing file.

    A ``state`` of 0 or None is written empty (a PID wheel has no ramp state). A write that
    fails (ENOSPC) raises OutputFileError (one line) and leaves nothing behind.
    """
    from stickslip_fw.files import AtomicFile

    si = columns.index("state") if "state" in columns else -1
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    n = 0
    for r in rows:
        cells = [fmt_value(v) for v in r]
        if si >= 0 and cells[si] in ("0", "None"):
            cells[si] = ""
        w.writerow(cells)
        n += 1
    f = AtomicFile(path, force=force)
    try:
        f.write(buf.getvalue(), n)
    except BaseException:
        f.abort()
        raise
    f.commit()
    return n


def read_trace(path: str | Path) -> dict[str, list[str]]:
    """Read a trace CSV into columns of strings (convert as needed)."""
    with open(path, newline="") as f:
        r = csv.reader(f)
        header = next(r)
        cols: dict[str, list[str]] = {h: [] for h in header}
        for row in r:
            for h, v in zip(header, row, strict=True):
                cols[h].append(v)
    return cols
