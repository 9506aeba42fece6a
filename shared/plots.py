"""PNG plots of a run log (matplotlib, Agg backend): the figures of the paper, from our logs.

- `com_zmp.png`: CoM and ZMP, reference against measured, x and y over time, single support
  shaded and mid-swing landing changes marked (paper Fig. 8 and 10).
- `swing.png`: the swing-foot reference over time with the mid-swing changes (Fig. 10).
- `latency.png`: histograms of the mapping, planning, link and replan latencies.
- `loop.png`: the motion loop's period and compute histograms (overruns past 2 ms).
- `course_top.png`: top view of the course (blocks from `/scene`) with planned against landed
  footsteps and the CoM path (Fig. 1 and 7).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M  # noqa: E402
from shared.analysis import LATENCY_KINDS, NOMINAL_PERIOD_MS, RunData, load_run  # noqa: E402

C_COM, C_ZMP, C_CP = "tab:blue", "tab:red", "tab:green"
C_LEFT, C_RIGHT = "tab:blue", "tab:orange"
DPI = 110


def _rect(cx: float, cy: float, yaw: float, sx: float, sy: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    loc = np.array([[sx, sy], [-sx, sy], [-sx, -sy], [sx, -sy]]) / 2.0
    return loc @ np.array([[c, -s], [s, c]]).T + np.array([cx, cy])


def _quat_yaw(q: dict[str, float]) -> float:
    return math.atan2(
        2.0 * (q["w"] * q["z"] + q["x"] * q["y"]), 1.0 - 2.0 * (q["y"] ** 2 + q["z"] ** 2)
    )


def _series(rows: list[dict], key: str, i: int) -> np.ndarray:
    out = np.full(len(rows), np.nan)
    for k, r in enumerate(rows):
        v = r.get(key)
        if v is not None and len(v) > i and v[i] is not None:
            out[k] = v[i]
    return out


def _single_support_spans(t: np.ndarray, phases: list[str]) -> list[tuple[float, float]]:
    spans, start = [], None
    for ti, ph in zip(t, phases, strict=True):
        single = "single" in ph or ph.startswith("ss")
        if single and start is None:
            start = ti
        elif not single and start is not None:
            spans.append((start, ti))
            start = None
    if start is not None:
        spans.append((start, t[-1]))
    return spans


def _mid_swing_times(run: RunData) -> list[float]:
    return [
        w["sim_time_s"]
        for w in run.sdb
        if w.get("ok") and w.get("index0_changed") and w.get("mid_swing")
    ]


def _no_data(ax: Any, what: str) -> None:
    ax.text(
        0.5,
        0.5,
        f"no {what} in this log",
        ha="center",
        va="center",
        transform=ax.transAxes,
        color="0.4",
    )


def plot_com_zmp(run: RunData, out: Path) -> Path:
    """CoM and ZMP reference vs measured in x and y (paper Fig. 8 and 10)."""
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    st = run.state
    if not st:
        for ax in axes:
            _no_data(ax, "/robot/state")
    else:
        t = np.array([r["sim_time_s"] for r in st])
        spans = _single_support_spans(t, [str(r.get("phase", "")) for r in st])
        for i, (ax, axis) in enumerate(zip(axes, "xy", strict=True)):
            for k, (a, b) in enumerate(spans):
                ax.axvspan(a, b, color="0.92", zorder=0, label="single support" if k == 0 else None)
            ax.plot(t, _series(st, "com_ref", i), "--", color=C_COM, lw=1.4, label="CoM reference")
            ax.plot(
                t, _series(st, "com", i), "-", color=C_COM, lw=1.0, alpha=0.85, label="CoM measured"
            )
            ax.plot(t, _series(st, "zmp_ref", i), "--", color=C_ZMP, lw=1.4, label="ZMP reference")
            ax.plot(
                t, _series(st, "zmp", i), "-", color=C_ZMP, lw=0.8, alpha=0.75, label="ZMP measured"
            )
            for k, tm in enumerate(_mid_swing_times(run)):
                ax.axvline(
                    tm, color="k", ls=":", lw=1.0, label="mid-swing replan" if k == 0 else None
                )
            ax.set_ylabel(f"{axis} [m]")
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="upper left", fontsize=8, ncol=3, framealpha=0.9)
    axes[-1].set_xlabel("sim time [s]")
    axes[0].set_title("CoM and ZMP: reference vs measured (cf. paper Fig. 8, 10)")
    fig.tight_layout()
    path = out / "com_zmp.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_swing(run: RunData, out: Path) -> Path:
    """Swing-foot reference x, y, z over time, with mid-swing changes (paper Fig. 10)."""
    fig, axes = plt.subplots(3, 1, figsize=(10, 6.5), sharex=True)
    st = [r for r in run.state if r.get("swing_ref") is not None]
    if not st:
        for ax in axes:
            _no_data(ax, "swing-foot reference")
    else:
        t = np.array([r["sim_time_s"] for r in st])
        for i, (ax, axis) in enumerate(zip(axes, "xyz", strict=True)):
            ax.plot(
                t,
                _series(st, "swing_ref", i),
                ".",
                ms=2.5,
                color="tab:purple",
                label="swing-foot reference",
            )
            for k, tm in enumerate(_mid_swing_times(run)):
                ax.axvline(
                    tm, color="k", ls=":", lw=1.0, label="mid-swing replan" if k == 0 else None
                )
            ax.set_ylabel(f"{axis} [m]")
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("sim time [s]")
    axes[0].set_title("Swing-foot reference (cf. paper Fig. 10)")
    fig.tight_layout()
    path = out / "swing.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_latency(run: RunData, out: Path) -> Path:
    """Histograms of the four stage latencies with their p50 and p99."""
    by_kind: dict[str, list[float]] = {}
    for r in run.latency:
        by_kind.setdefault(str(r["kind"]), []).append(float(r["ms"]))
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5))
    for ax, kind in zip(axes.flat, LATENCY_KINDS, strict=True):
        v = np.asarray(by_kind.get(kind, []), dtype=float)
        if v.size == 0:
            _no_data(ax, f"{kind} samples")
        else:
            ax.hist(v, bins=min(40, max(5, v.size // 3)), color="tab:blue", alpha=0.8)
            p50, p99 = np.percentile(v, [50, 99])
            ax.axvline(p50, color="k", lw=1.2, label=f"p50 {p50:.2f} ms")
            ax.axvline(p99, color="tab:red", lw=1.2, ls="--", label=f"p99 {p99:.2f} ms")
            if kind == "replan":
                ax.axvline(120.0, color="0.3", lw=1.0, ls=":", label="paper: 120 ms")
            ax.legend(fontsize=8)
        ax.set_title(f"{kind} latency (n={v.size})")
        ax.set_xlabel("ms")
        ax.set_ylabel("samples")
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    path = out / "latency.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_loop(run: RunData, out: Path) -> Path:
    """Period and compute histograms of the 500 Hz loop (log scale: the tail matters)."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    overruns = sum(1 for r in run.loop if r.get("overrun"))
    for ax, key, title in (
        (axes[0], "period_ms", "loop period"),
        (axes[1], "compute_ms", "tick compute"),
    ):
        v = np.array([r[key] for r in run.loop if r.get(key) is not None], dtype=float)
        if v.size == 0:
            _no_data(ax, "/loop")
        else:
            hi = max(
                2.5 * NOMINAL_PERIOD_MS if key == "period_ms" else NOMINAL_PERIOD_MS * 1.2,
                float(np.percentile(v, 99.9)) * 1.1,
            )
            ax.hist(
                np.clip(v, 0, hi), bins=60, range=(0, hi), color="tab:green", alpha=0.8, log=True
            )
            ax.axvline(NOMINAL_PERIOD_MS, color="tab:red", ls="--", lw=1.2, label="2 ms (500 Hz)")
            p50, p99 = np.percentile(v, [50, 99])
            ax.axvline(p99, color="k", ls=":", lw=1.0, label=f"p99 {p99:.3f} ms")
            ax.set_title(f"{title}: p50 {p50:.3f} ms, max {v.max():.2f} ms")
            ax.legend(fontsize=8)
        ax.set_xlabel("ms (last bin includes everything beyond)")
        ax.set_ylabel("ticks")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"motion loop: {len(run.loop)} ticks, {overruns} overruns")
    fig.tight_layout()
    path = out / "loop.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_course_top(run: RunData, out: Path) -> Path:
    """Top view: blocks (start pose dashed if moved), planned targets vs landed soles, CoM path."""
    fig, ax = plt.subplots(figsize=(12, 5.5))
    pts: list[np.ndarray] = []
    if run.course_versions:
        first, last = run.course_versions[0][1], run.course_versions[-1][1]
        labels = {i: t["text"] for i, t in enumerate(last.get("texts", []))}
        meta = {kv["key"]: kv["value"] for kv in last.get("metadata", [])}
        movable = set(filter(None, meta.get("movable", "").split(",")))
        first_movable = True
        for i, (c0, c1) in enumerate(
            zip(first.get("cubes", []), last.get("cubes", []), strict=False)
        ):
            p0, p1 = c0["pose"]["position"], c1["pose"]["position"]
            corners = _rect(
                p1["x"],
                p1["y"],
                _quat_yaw(c1["pose"]["orientation"]),
                c1["size"]["x"],
                c1["size"]["y"],
            )
            col = c1["color"]
            face = (col["r"], col["g"], col["b"], 0.45)
            is_movable = labels.get(i) in movable
            ax.add_patch(
                Polygon(
                    corners,
                    closed=True,
                    fc=face,
                    ec="0.3",
                    lw=0.8,
                    zorder=1,
                    hatch="///" if is_movable else None,
                    label="movable block" if is_movable and first_movable else None,
                )
            )
            first_movable = first_movable and not is_movable
            pts.append(corners)
            if math.hypot(p1["x"] - p0["x"], p1["y"] - p0["y"]) > 1e-4:
                c_old = _rect(
                    p0["x"],
                    p0["y"],
                    _quat_yaw(c0["pose"]["orientation"]),
                    c0["size"]["x"],
                    c0["size"]["y"],
                )
                ax.add_patch(
                    Polygon(c_old, closed=True, fill=False, ec="0.3", ls="--", lw=1.0, zorder=1)
                )
                ax.annotate(
                    "",
                    xy=(p1["x"], p1["y"]),
                    xytext=(p0["x"], p0["y"]),
                    arrowprops={"arrowstyle": "->", "color": "0.2"},
                    zorder=2,
                )
            if i in labels and c1["size"]["x"] < 0.6:
                ax.text(
                    p1["x"],
                    p1["y"] + c1["size"]["y"] / 2 + 0.02,
                    labels[i],
                    ha="center",
                    va="bottom",
                    fontsize=7,
                    color="0.25",
                )
    # superseded landing targets (the index-0 target before each mid-swing change)
    prev: list[list[Any]] = []
    first_old = True
    for w in run.sdb:
        if not w.get("ok"):
            continue
        fs = w.get("footsteps") or []
        if w.get("index0_changed") and w.get("mid_swing") and fs:
            same = [r for r in prev if r[0] == fs[0][0]]
            old = (
                min(same, key=lambda r: math.hypot(r[1] - fs[0][1], r[2] - fs[0][2]))
                if same
                else None
            )
            if old is not None:
                ax.add_patch(
                    Polygon(
                        _rect(old[1], old[2], old[4], SOLE_LENGTH_M, SOLE_WIDTH_M),
                        closed=True,
                        fill=False,
                        ec="tab:purple",
                        ls=":",
                        lw=1.3,
                        zorder=3,
                        label="target before mid-swing change" if first_old else None,
                    )
                )
                first_old = False
        prev = fs
    first_t, first_l = True, {"left": True, "right": True}
    for s in run.steps:
        tx, ty, _, tyaw = s["target"]
        lx, ly, _, lyaw = s["landed"]
        side = s.get("foot", "left")
        col = C_LEFT if side == "left" else C_RIGHT
        ax.add_patch(
            Polygon(
                _rect(tx, ty, tyaw, SOLE_LENGTH_M, SOLE_WIDTH_M),
                closed=True,
                fill=False,
                ec="k",
                ls="--",
                lw=1.0,
                zorder=4,
                label="planned target" if first_t else None,
            )
        )
        first_t = False
        bad = s.get("edge_margin_m") is not None and s["edge_margin_m"] < 0
        ax.add_patch(
            Polygon(
                _rect(lx, ly, lyaw, SOLE_LENGTH_M, SOLE_WIDTH_M),
                closed=True,
                fc=(1.0, 0.2, 0.2, 0.6) if bad else col,
                alpha=0.55,
                ec=col,
                lw=1.0,
                zorder=5,
                label=f"landed {side}" if first_l[side] else None,
            )
        )
        first_l[side] = False
        ax.text(lx, ly, str(s.get("index", "")), ha="center", va="center", fontsize=6, zorder=6)
        pts.append(np.array([[lx, ly], [tx, ty]]))
    if run.state:
        com = np.array(
            [
                [r["com"][0], r["com"][1]]
                for r in run.state
                if r.get("com") and r["com"][0] is not None and r["com"][1] is not None
            ]
        )
        if com.size:
            ax.plot(com[:, 0], com[:, 1], "-", color="0.15", lw=1.0, zorder=6, label="CoM path")
            pts.append(com)
    if pts:
        allp = np.vstack(pts)
        lo, hi = allp.min(axis=0) - 0.1, allp.max(axis=0) + 0.1
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    else:
        _no_data(ax, "course or footsteps")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.set_title("Top view: planned vs landed footsteps (cf. paper Fig. 1, 7)")
    handles, labels_ = ax.get_legend_handles_labels()
    if handles:
        ax.legend(
            loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=6, fontsize=8, frameon=False
        )
    fig.tight_layout()
    path = out / "course_top.png"
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def make_plots(path: str | Path, out_dir: str | Path, *, run: RunData | None = None) -> list[Path]:
    """Write the PNG plots of the log at `path` into `out_dir`; their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run = run if run is not None else load_run(path)
    return [
        plot_com_zmp(run, out),
        plot_swing(run, out),
        plot_latency(run, out),
        plot_loop(run, out),
        plot_course_top(run, out),
    ]
