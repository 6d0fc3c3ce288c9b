"""A study: many logs -> tables -> statistics -> figures -> report (+ a stats .rrd).

The thin tool under ``sanav stats`` and ``sanav demo``; the pure parts live in
:mod:`analysis.collect`, :mod:`analysis.stats`, :mod:`analysis.figures` and :mod:`analysis.report`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from analysis.collect import tables_from_log
from analysis.figures import MapGeometry, render_figures
from analysis.report import ReportFiles, summary_text, write_report
from analysis.stats import AnalysisStats, compute_stats
from analysis.tables import AnalysisTables
from sanav_replay.batch import log_name, run_batch
from sanav_replay.errors import BadInputError, SanavError


@dataclass(frozen=True)
class StudyResult:
    files: ReportFiles
    stats: AnalysisStats
    stats_rrd: Path
    summary: str
    failed: tuple[tuple[Path | str, str], ...]


def _collect(path: Path | str) -> tuple[AnalysisTables, MapGeometry, str]:
    tables, geometry = tables_from_log(path)
    scenario = tables.scenarios()[0]
    return tables, geometry, scenario


def run_study(logs: Sequence[Path | str], out_dir: str | Path, *, jobs: int = 1, progress: bool = True,
              scheduler: str | None = None) -> StudyResult:
    out = Path(out_dir)
    results = run_batch(_collect, list(logs), jobs=jobs, scheduler=scheduler, progress=progress, desc="stats")
    ok = [r for r in results if not isinstance(r, SanavError)]
    failed = tuple((p, str(r)) for p, r in zip(logs, results, strict=True) if isinstance(r, SanavError))
    if not ok:
        raise BadInputError("none of the logs could be read: " + "; ".join(f"{log_name(p)}: {e}" for p, e in failed))
    tables = AnalysisTables.concat(*(t for t, _, _ in ok))
    maps: dict[str, MapGeometry] = {}
    for _, geometry, scenario in ok:
        maps.setdefault(scenario, geometry)
    stats = compute_stats(tables)
    figures = render_figures(tables, out / "figures", maps=maps, stats=stats)
    files = write_report(out, tables, stats, figures)
    rrd = _stats_rrd(stats, out / "stats.rrd")
    return StudyResult(files, stats, rrd, summary_text(stats), failed)


def _stats_rrd(stats: AnalysisStats, path: Path) -> Path:
    from sanav_replay.rerun_adapter import write_stats_rrd

    rows = [(e.scenario, str(e.tracker), int(e.node), float(e.summary.mean), e.summary.ci95_low, e.summary.ci95_high)
            for e in stats.errors if e.node is not None and e.summary.mean is not None]
    return write_stats_rrd(path, rows)
