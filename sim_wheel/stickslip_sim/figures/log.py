"""Plots of a trace CSV or a bus log (``stickslip plot``): matplotlib with the Agg backend."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stickslip_fw.buslog.decode import TRACE_COLUMNS, trace_rows
from stickslip_fw.buslog.logio import iter_log, split_suffix
from stickslip_fw.runtime.files import write_via
from stickslip_fw.runtime.trace import read_trace
from stickslip_fw.wire.frames import CanAdapter

__all__ = [
    "PLANT_BAND_COLUMNS",
    "PLOT_SUFFIXES",
    "PlotError",
    "load_plot_data",
    "plot_format",
    "plot_trace",
]


class PlotError(ValueError):
    """Nothing to plot / bad selection; ``str()`` is one line."""


_PLOT_QUANTITIES = (("torque", "torque [Nm]"), ("omega", "omega [rad/s]"),
                    ("alpha_hat", "alpha_hat [rad/s^2]"), ("state", "ramp state"))
#: Plant truth of a simulated trace: traction against the friction band [N].
PLANT_BAND_COLUMNS = ("traction", "mu_s_n", "mu_k_n")
#: Image formats :func:`plot_trace` writes, by suffix.
PLOT_SUFFIXES = (".png", ".svg", ".pdf")
_LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 1)))


def plot_format(path: str | Path) -> str:
    """The image format of ``path`` by its suffix (png, svg, pdf); PlotError otherwise."""
    sfx = Path(path).suffix.lower()
    if sfx not in PLOT_SUFFIXES:
        raise PlotError(f"{Path(path).name}: cannot tell the image format; name it "
                        f"{', '.join(PLOT_SUFFIXES)}")
    return sfx[1:]


def _groups(data: dict[str, list[float]], idx: dict[int, list[int]],
            keys: Sequence[str]) -> list[list[int]]:
    """Wheels whose series are identical in ``keys`` (drawn once, labelled together)."""
    out: list[tuple[tuple[Any, ...], list[int]]] = []
    for w, ii in idx.items():
        if not ii:
            continue
        sig = tuple(tuple(round(data[k][i], 9) if math.isfinite(data[k][i]) else None
                          for i in ii) for k in keys)
        for s, ws in out:
            if s == sig:
                ws.append(w)
                break
        else:
            out.append((sig, [w]))
    return [ws for _, ws in out]


def _label(ws: Sequence[int]) -> str:
    return (f"wheel {ws[0]}" if len(ws) == 1
            else f"wheels {', '.join(map(str, ws))} (identical)")


def _is_trace_csv(path: Path) -> bool:
    with open(path, newline="") as f:
        header = next(csv.reader(f), [])
    return {"t", "wheel", "torque"} <= set(header)


def load_plot_data(path: str | Path, adapter: CanAdapter | None = None) -> dict[str, list[float]]:
    """Columns t, wheel, omega, alpha_hat, state, torque (floats; state NaN for PID wheels)
    from a trace CSV (design's trace columns) or from any python-can bus log (reconstructed
    from CTRL_TELEMETRY as ``stickslip decode --trace`` does).
    """
    p = Path(path)
    sfx, _ = split_suffix(p)
    cols = ("t", "wheel", "omega", "alpha_hat", "state", "torque")
    if sfx == ".csv" and _is_trace_csv(p):
        raw = read_trace(p)
        missing = [c for c in cols if c not in raw]
        if missing:
            raise PlotError(f"{p.name}: trace CSV lacks columns {', '.join(missing)}")

        def num(s: str) -> float:
            try:
                return float(s) if s != "" else math.nan
            except ValueError:
                raise PlotError(f"{p.name}: not a number: {s!r}") from None

        data = {c: [num(v) for v in raw[c]] for c in cols}
        for extra in ("slip", *PLANT_BAND_COLUMNS):  # plant truth of a simulated trace
            if extra in raw:
                data[extra] = [num(v) for v in raw[extra]]
        return data
    ad = adapter if adapter is not None else CanAdapter()
    data = {c: [] for c in (*cols, "slip")}
    si = TRACE_COLUMNS.index("slip")
    for r in trace_rows(iter_log(p), ad):
        for i, c in enumerate(cols):
            v = r[i]
            fv = float(v)  # type: ignore[arg-type]
            data[c].append(math.nan if c == "state" and fv == 0 else fv)
        data["slip"].append(float(r[si]))  # type: ignore[arg-type]
    return data


def plot_trace(
    data: dict[str, list[float]],
    out: str | Path,
    *,
    wheels: Sequence[int] | None = None,
    t0: float | None = None,
    t1: float | None = None,
    title: str | None = None,
) -> list[int]:
    """Draw torque / omega / alpha_hat / ramp state over time into ``out`` (PNG, SVG or PDF by
    its suffix), atomically: one subplot per quantity, one line per wheel (colour and line
    style per wheel; wheels with identical data drawn once and labelled together);
    slip-flagged ticks marked on alpha_hat. A panel with no data (alpha_hat and ramp state
    of PID-only runs) is left out and the title says so; with the plant truth of a simulated
    trace (traction, mu_s_n, mu_k_n) the first panel is the traction against the friction
    band. Returns the wheels drawn. PlotError if the selection is empty.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    if t0 is not None and t1 is not None and t1 <= t0:
        raise PlotError(f"--t1 ({t1}) must be > --t0 ({t0})")
    t, wh = data["t"], data["wheel"]
    present = sorted({int(w) for w in wh})
    if not present:
        raise PlotError("no controller telemetry (CTRL_TELEMETRY after a SYNC) in the input")
    chosen = present if wheels is None else [w for w in wheels if w in present]
    if wheels is not None:
        absent = [w for w in wheels if w not in present]
        if absent:
            raise PlotError(f"no data for wheel(s) {', '.join(map(str, absent))}; "
                            f"present: {', '.join(map(str, present))}")
    idx: dict[int, list[int]] = {w: [] for w in chosen}
    for i, (ti, wi) in enumerate(zip(t, wh, strict=True)):
        w = int(wi)
        if w in idx and (t0 is None or ti >= t0) and (t1 is None or ti <= t1):
            idx[w].append(i)
    if not any(idx.values()):
        raise PlotError(f"no samples in the time window [{t0}, {t1}]")
    fmt = plot_format(out)

    def has_data(q: str) -> bool:
        vals = [data[q][i] for ii in idx.values() for i in ii] if q in data else []
        return any(math.isfinite(v) and v != 0.0 for v in vals)

    quantities = [(q, lab) for q, lab in _PLOT_QUANTITIES
                  if q in ("torque", "omega") or has_data(q)]
    band = all(c in data for c in PLANT_BAND_COLUMNS) and has_data("mu_s_n")
    left_out = [lab.split(" [")[0] for q, lab in _PLOT_QUANTITIES
                if (q, lab) not in quantities]
    keys = [q for q, _ in quantities] + (["traction"] if band else [])
    groups = _groups(data, idx, keys)
    n_panels = len(quantities) + (1 if band else 0)
    fig, grid = plt.subplots(n_panels, 1, sharex=True, figsize=(10, 2.3 * n_panels + 0.8),
                             squeeze=False)
    axes = list(grid[:, 0])
    colors = [f"C{i}" for i in range(10)]  # matplotlib's default cycle (tab10)
    try:
        slip = data.get("slip")
        for gi, ws in enumerate(groups):
            ii = idx[ws[0]]
            style = {"color": colors[(ws[0] - 1) % 10],
                     "linestyle": _LINESTYLES[gi % len(_LINESTYLES)],
                     "linewidth": 1.1, "label": _label(ws)}
            xs = [t[i] for i in ii]
            row = 0
            if band:
                ax = axes[0]
                ax.plot(xs, [data["traction"][i] for i in ii], **style)
                if gi == 0 or len(groups) <= 2:
                    lo = [data["mu_k_n"][i] for i in ii]
                    hi = [data["mu_s_n"][i] for i in ii]
                    ax.fill_between(xs, lo, hi, color=style["color"], alpha=0.12,
                                    label=f"[mu_k N, mu_s N] {_label(ws)}")
                row = 1
            for ax, (q, _lab) in zip(axes[row:], quantities, strict=True):
                ys = [data[q][i] for i in ii]
                if q == "state":
                    ax.step(xs, ys, where="post", **style)
                else:
                    ax.plot(xs, ys, **style)
                if q == "alpha_hat" and slip is not None:
                    sx = [t[i] for i in ii if slip[i] > 0]
                    sy = [data[q][i] for i in ii if slip[i] > 0]
                    if sx:
                        ax.plot(sx, sy, "o", markersize=2.5, color=style["color"])
        ylabels = (["traction T [N]"] if band else []) + [lab for _, lab in quantities]
        for ax, lab in zip(axes, ylabels, strict=True):
            ax.set_ylabel(lab)
            ax.grid(True, alpha=0.3)
        if band:
            axes[0].set_title("traction against the friction band [mu_k N, mu_s N] "
                              "(plant truth)", fontsize="small")
        if any(q == "state" for q, _ in quantities):
            axes[-1].set_yticks([2, 3], ["2 dec", "3 inc"])
        axes[-1].set_xlabel("t [s]")
        axes[0].legend(loc="upper right", fontsize="small", ncol=min(len(groups), 3))
        head = title or ""
        if left_out:
            head += (" " if head else "") + f"(no {' or '.join(left_out)}: PID wheels only)"
        if head:
            fig.suptitle(head)
        fig.tight_layout()
        write_via(out, lambda tmp: fig.savefig(tmp, format=fmt, dpi=100), force=True)
    finally:
        plt.close(fig)
    return [w for w, ii in idx.items() if ii]
