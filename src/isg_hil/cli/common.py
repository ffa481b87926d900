"""What several `isg-hil` verbs print or read the same way: warnings, progress lines, comparisons."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def writes_mf4(args) -> bool:
    """Whether a bench run writes MF4: `--mf4`, or a `--trace` named .mf4."""
    from isg_hil.bus.mf4 import is_mf4

    return bool(args.mf4) or (args.trace is not None and is_mf4(args.trace))


def warn(text: str) -> None:
    print(f"isg-hil: warning: {text}", file=sys.stderr, flush=True)


def say(text: str) -> None:
    print(f"isg-hil: {text}", file=sys.stderr, flush=True)


def recorded_time_scale(trace: Path) -> float:
    """The time scale of the run that wrote `trace` (its summary.json), else 1."""
    try:
        return float(json.loads((trace.parent / "summary.json").read_text())["bus"]["time_scale"])
    except (OSError, ValueError, KeyError, TypeError):
        return 1.0


def print_diffs(title: str, diffs, as_json: bool) -> int:
    """Print a signal-by-signal comparison (`isg_hil.bus.compare`); returns the number of signals that differ."""
    from rich.console import Console
    from rich.table import Table

    failed = [d for d in diffs if not d.ok]
    if as_json:
        print(json.dumps([d.__dict__ | {"ok": d.ok} for d in diffs], indent=2))
        return len(failed)
    table = Table(title=f"{title}: {len(failed)} of {len(diffs)} signals differ")
    for col in ("message", "signal", "compared", "mismatched", "worst", "tolerance", "first mismatch s"):
        table.add_column(col, justify="left" if col in ("message", "signal") else "right")
    for d in diffs:
        mismatched = f"[red]{d.mismatched}[/]" if not d.ok else str(d.mismatched)
        table.add_row(d.message, d.signal, str(d.compared), mismatched, f"{d.worst:.4g}", f"{d.tolerance:.4g}",
                      "-" if d.first_mismatch_s is None else f"{d.first_mismatch_s:.2f}")
    Console().print(table)
    return len(failed)
