"""`stepstone analyze LOG.mcap [--json] [--plots DIR]`: a run's log analysed (shared.analysis),
reported, and plotted (shared.plots).

Exit codes: 0 a whole log; 1 a damaged or truncated log, analysed as far as it could be read (an
`INCOMPLETE: ...` line says what was lost: chunks, messages where the file says how many, the log
time ranges of the lost chunks; on stderr with `--json`, whose JSON has it under `incomplete`);
2 an unreadable log (missing, not MCAP, nothing readable after the magic) or a bad `--plots`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from shared.analysis import analyze_run, format_report, load_run
from shared.recorder import LogError, json_safe

EXIT_OK, EXIT_INCOMPLETE, EXIT_BAD_LOG = 0, 1, 2


def _plots_dir_problem(d: str) -> str | None:
    """Why `--plots d` cannot be written into, or None."""
    p = Path(d)
    for q in (p, *p.parents):
        if q.exists():
            if not q.is_dir():
                return f"{q} is not a directory" if q == p else f"{q} is a file, not a directory"
            return None
    return None


def main(ns: argparse.Namespace) -> int:
    """`stepstone analyze`: 0; 1 when the log is damaged or truncated (analysed as far as it
    could be read; an `INCOMPLETE:` line says what was lost); 2 with a message for a missing /
    unreadable log or a bad `--plots` folder."""
    path = Path(ns.log)
    plots = getattr(ns, "plots", None)
    if plots:
        why = _plots_dir_problem(plots)
        if why:
            print(f"stepstone analyze: --plots: {why}", file=sys.stderr)
            return EXIT_BAD_LOG
    try:
        run = load_run(path)
        report = analyze_run(run)
    except LogError as e:
        print(f"stepstone analyze: cannot read log: {e}", file=sys.stderr)
        return EXIT_BAD_LOG
    except Exception as e:  # noqa: BLE001 - a damaged log must give a message, not a traceback
        print(f"stepstone analyze: unreadable log {path}: {type(e).__name__}: {e}", file=sys.stderr)
        return EXIT_BAD_LOG
    if plots:
        from shared.plots import make_plots  # lazy: matplotlib costs ~1.3 s, only --plots needs it

        try:
            report["plots"] = [str(p) for p in make_plots(path, plots, run=run)]
        except OSError as e:
            print(f"stepstone analyze: --plots: cannot write into {plots}: {e}", file=sys.stderr)
            return EXIT_BAD_LOG
    if getattr(ns, "json", False):
        print(json.dumps(json_safe(report), indent=1, allow_nan=False))
        if run.incomplete_line:  # stdout stays JSON
            print(f"stepstone analyze: {run.incomplete_line}", file=sys.stderr)
    else:
        print(format_report(report))
        if report.get("plots"):
            print("plots: " + ", ".join(report["plots"]))
    return EXIT_INCOMPLETE if run.incomplete_line else EXIT_OK
