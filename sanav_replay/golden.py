"""Golden results for regression checks: what a replay of a log must keep producing.

A golden file sits beside its log (``run.mcap`` -> ``run.golden.json``) and holds the plans,
the per-node errors and summary statistics of a replay. :func:`compare_golden` lists every
quantity with its golden value, its value now, its tolerance and whether it moved.

Tolerances (stated, not hoped for): frame count, end state, obstacle count and no-path
reason exact; plan nodes within 1e-6 m (same count); per-node errors within 0.05
percentage points; RMSE against ground truth within 1 mm; executed clearance within 1 mm
of the golden value. Besides the golden comparison one limit is checked on every run: the
executed clearance must be at least planner.margin_m / 2 (a run that came closer fails even
when it did so in the golden replay too). Replays are deterministic on
one machine; the tolerances absorb floating-point differences between builds of OpenCV
and NumPy.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sanav_replay.errors import BadInputError
from sanav_replay.replay import ReplayReport

GOLDEN_FORMAT = "sanav.golden/1"
PLAN_TOL_M = 1e-6
NODE_ERROR_TOL_PCT = 0.05
RMSE_TOL_M = 1e-3
CLEARANCE_TOL_M = 1e-3


def golden_path(log_path: str | Path) -> Path:
    p = Path(log_path)
    return p.with_name(p.stem + ".golden.json")


def golden_from_report(report: ReplayReport) -> dict[str, Any]:
    ne = report.node_errors
    return {
        "format": GOLDEN_FORMAT,
        "log": Path(report.log).name,
        "frames": report.frames,
        "state": report.state,
        "no_path_reason": report.no_path_reason,
        "obstacle_count": report.obstacles.replayed_count if report.obstacles else None,
        "plans": report.replayed_plans,
        "node_errors": {"klt_pct": list(ne.klt_pct), "kf_pct": list(ne.kf_pct)} if ne else None,
        "truth_rmse_m": {"klt": _num(ne.klt_truth_rmse_m), "kf": _num(ne.kf_truth_rmse_m)} if ne else None,
        "clearance": ({"source": report.clearance.source, "closest_m": _num(report.clearance.closest_clearance_m)}
                      if report.clearance is not None else None),
    }


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


def write_golden(report: ReplayReport) -> Path:
    path = golden_path(report.log)
    path.write_text(json.dumps(golden_from_report(report), indent=1, sort_keys=True) + "\n")
    return path


def _read_url_golden(log_url: str) -> tuple[str, str]:
    """(golden URL, its text) beside a log URL (``s3://b/run.mcap`` -> ``s3://b/run.golden.json``)."""
    from sanav_replay.log.remote import storage_error, url_filesystem

    url = log_url.rsplit(".", 1)[0] + ".golden.json" if log_url.endswith(".mcap") else log_url + ".golden.json"
    fs, fpath = url_filesystem(url)
    try:
        return url, bytes(fs.cat_file(fpath)).decode()
    except FileNotFoundError:
        raise BadInputError(f"no golden results for {log_url} ({url} missing)",
                            hint="create them with sanav check --update-golden on a local copy") from None
    except Exception as err:  # noqa: BLE001 - storage failures are one line
        raise storage_error(url, err) from None


def read_golden(log_path: str | Path) -> dict[str, Any]:
    from sanav_replay.log.remote import is_url

    path: Path | str
    if is_url(log_path):
        path, text = _read_url_golden(str(log_path))
    else:
        path = golden_path(log_path)
        if not path.is_file():
            raise BadInputError(f"no golden results for {Path(log_path).name} ({path.name} missing)",
                                hint="create them with sanav check --update-golden")
        text = path.read_text()
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise BadInputError(f"{path} is not valid JSON ({err})", hint="regenerate with --update-golden") from None
    if data.get("format") != GOLDEN_FORMAT:
        raise BadInputError(f"{path} is not a {GOLDEN_FORMAT} file", hint="regenerate with --update-golden")
    return data


@dataclass(frozen=True)
class CheckItem:
    """One checked quantity; ``golden`` and ``now`` keep their types (number, text or None)."""

    log: str
    quantity: str
    golden: float | int | str | None
    now: float | int | str | None
    tolerance: str
    ok: bool
    limit: bool = False
    """A limit every run must meet (executed clearance >= margin / 2), not a golden comparison."""
    detail: str = ""
    """Where and when (a limit row: what the run came closest to, the frame and time, the source)."""

    @property
    def status(self) -> str:
        """``ok``; ``MOVED`` (differs from the golden value) or ``TOO CLOSE`` (a limit not met)."""
        return "ok" if self.ok else ("TOO CLOSE" if self.limit else "MOVED")

    @property
    def golden_text(self) -> str:
        return show_value(self.golden)

    @property
    def now_text(self) -> str:
        return show_value(self.now)


def _item(log: str, quantity: str, golden: Any, now: Any, tol: str, ok: bool) -> CheckItem:
    return CheckItem(log, quantity, golden, now, tol, ok)


def show_value(v: Any) -> str:
    """A checked value for the table (floats to 6 significant digits)."""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def compare_golden(report: ReplayReport, golden: dict[str, Any]) -> list[CheckItem]:
    """Every checked quantity of one log (ok or moved)."""
    now = golden_from_report(report)
    log = now["log"]
    items = [
        _item(log, q, golden.get(q), now[q], "exact", golden.get(q) == now[q])
        for q in ("frames", "state", "no_path_reason", "obstacle_count")
    ]
    for kind in sorted(set(golden.get("plans") or {}) | set(now["plans"])):
        g = (golden.get("plans") or {}).get(kind)
        n = now["plans"].get(kind)
        if g is None or n is None or len(g) != len(n):
            items.append(_item(log, f"plan {kind} nodes", None if g is None else len(g),
                               None if n is None else len(n), "exact", False))
            continue
        worst = max((math.dist(a, b) for a, b in zip(g, n, strict=True)), default=0.0)
        items.append(_item(log, f"plan {kind} max node shift m", 0.0, worst, f"<= {PLAN_TOL_M:g}", worst <= PLAN_TOL_M))
    g_ne, n_ne = golden.get("node_errors"), now["node_errors"]
    if (g_ne is None) != (n_ne is None):
        items.append(_item(log, "node errors", "present" if g_ne else "none", "present" if n_ne else "none",
                           "exact", False))
    elif g_ne is not None and n_ne is not None:
        for tracker in ("klt_pct", "kf_pct"):
            g, n = g_ne[tracker], n_ne[tracker]
            if len(g) != len(n):
                items.append(_item(log, f"{tracker} node count", len(g), len(n), "exact", False))
                continue
            worst_i = max(range(len(g)), key=lambda i: abs(g[i] - n[i]), default=None)
            diff = 0.0 if worst_i is None else abs(g[worst_i] - n[worst_i])
            items.append(_item(log, f"{tracker.replace('_pct', '')} error % (worst node {worst_i})",
                               g[worst_i] if worst_i is not None else 0.0,
                               n[worst_i] if worst_i is not None else 0.0,
                               f"+-{NODE_ERROR_TOL_PCT}", diff <= NODE_ERROR_TOL_PCT))
        for tracker in ("klt", "kf"):
            g_r = (golden.get("truth_rmse_m") or {}).get(tracker)
            n_r = (now.get("truth_rmse_m") or {}).get(tracker)
            if g_r is None and n_r is None:
                continue
            ok = g_r is not None and n_r is not None and abs(g_r - n_r) <= RMSE_TOL_M
            items.append(_item(log, f"{tracker} RMSE vs truth m", g_r, n_r, f"+-{RMSE_TOL_M:g}", ok))
    return items + _clearance_items(log, report, golden.get("clearance"), now["clearance"])


_SOURCE_SHORT = {"ground_truth": "GT", "kf_track": "KF"}
"""How the check table names the clearance's source (ground truth, the KF track)."""


def _clearance_items(log: str, report: ReplayReport, golden: dict[str, Any] | None,
                     now: dict[str, Any] | None) -> list[CheckItem]:
    """The executed clearance against its golden value (when the golden file has one) and the
    margin / 2 limit (every run whose clearance is known)."""
    items = []
    if golden is not None:  # golden files written before the clearance existed have none
        g_m = golden.get("closest_m")
        n_m = now.get("closest_m") if now else None
        src = _SOURCE_SHORT.get((now or golden).get("source", ""), "")
        same = golden.get("source") == (now or {}).get("source")
        ok = same and (g_m == n_m or (g_m is not None and n_m is not None and abs(g_m - n_m) <= CLEARANCE_TOL_M))
        items.append(_item(log, f"clearance m ({src})", g_m, n_m, f"+-{CLEARANCE_TOL_M:g}", ok))
    c = report.clearance
    if c is not None and math.isfinite(c.closest_clearance_m):
        detail = (f"clearance {c.closest_clearance_m:.4f} m to {c.closest_to} at frame {c.closest_frame} "
                  f"({c.closest_time_s:.2f} s), {c.source.replace('_', ' ')}")
        items.append(CheckItem(log, f"{_SOURCE_SHORT[c.source]} clearance >= margin/2", c.required_m,
                               c.closest_clearance_m, f">= {c.required_m:g} m", c.ok, limit=True, detail=detail))
    return items
