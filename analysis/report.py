"""Reports: every table and statistic as CSV + Parquet, a Markdown report, a self-contained HTML report.

``write_report`` lays out ``out_dir`` as::

    report.md          Markdown; links figures/*.png and tables/*.csv (relative, all exist)
    report.html        one file: figures embedded as base64 data URIs, links only to tables/*
    stats.json         AnalysisStats.to_json()
    tables/<name>.csv, tables/<name>.parquet   the five input tables, the statistics tables, table_5_1
    figures/<name>.png the figures (copied in when they were rendered elsewhere)

Both documents are rendered from one list of blocks, so they say the same thing.
``summary_text`` is the plain-text summary for a terminal.
"""

from __future__ import annotations

import base64
import html
import math
import shutil
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from analysis.figures import FigureFile
from analysis.stats import (
    AnalysisStats,
    ErrorStat,
    PairedComparison,
    ScenarioOverview,
    Summary,
    VelocityUnit,
    heading_table,
)
from analysis.tables import START_NODE, AnalysisTables, Tracker
from sanav_replay import __version__
from sanav_replay.errors import BadInputError
from sanav_replay.text_table import format_table

NA = "-"
"""How an unavailable number is printed."""
_TEST_NAMES = {"wilcoxon": "exact Wilcoxon signed-rank test over trials", "t": "paired t-test over trials"}


@dataclass(frozen=True)
class ReportFiles:
    """Every file ``write_report`` wrote (absolute paths)."""

    out_dir: Path
    markdown: Path
    html: Path
    stats_json: Path
    csv: tuple[Path, ...]
    parquet: tuple[Path, ...]
    figures: tuple[Path, ...]

    def all_files(self) -> tuple[Path, ...]:
        return (self.markdown, self.html, self.stats_json, *self.csv, *self.parquet, *self.figures)


# ---------------------------------------------------------------------------------------------
# number formatting


def fmt(x: float | int | None, digits: int = 2) -> str:
    """A number for a report cell; None / NaN print as '-'."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return NA
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    return f"{x:.{digits}f}"


def fmt_p(p: float | None) -> str:
    if p is None:
        return NA
    return f"{p:.2e}" if p < 1e-3 else f"{p:.3f}"


def fmt_mean_std(s: Summary, digits: int = 2) -> str:
    if s.mean is None:
        return NA
    return fmt(s.mean, digits) + ("" if s.std is None else f" +- {fmt(s.std, digits)}")


def fmt_ci(s: Summary, digits: int = 2) -> str:
    if s.ci95_low is None or s.ci95_high is None:
        return "no CI (n=1)" if s.n == 1 else NA
    return f"[{fmt(s.ci95_low, digits)}, {fmt(s.ci95_high, digits)}]"


def fmt_values(s: Summary, digits: int = 2) -> str:
    """The samples themselves (kept when n < 5), else min / max."""
    if s.values:
        return ", ".join(fmt(v, digits) for v in s.values)
    return NA if s.min is None else f"{fmt(s.min, digits)} / {fmt(s.max, digits)}"


def fmt_completion(o: ScenarioOverview) -> str:
    """e.g. '3/3 goal' or '2/3 goal; 5 nodes not reached'."""
    goal = NA if o.n_reached_goal is None else f"{o.n_reached_goal}/{o.n_trials} goal"
    missed = o.nodes_not_reached
    return goal + (f"; {missed} nodes not reached" if missed else "")


def fmt_trial_completion(o: ScenarioOverview, trial: int | None) -> str:
    c = None if trial is None else o.completion_of(trial)
    return NA if c is None else c.text


def _yes_no(b: bool | None) -> str:
    return NA if b is None else ("yes" if b else "no")


# ---------------------------------------------------------------------------------------------
# the terminal summary


SUMMARY_HEADERS = (
    "scenario", "trials", "completion", "KLT err %", "KLT 95% CI", "KF err %", "KF 95% CI",
    "KLT-KF pp", "p (t, trials)", "plans same", "x-track mean m", "x-track max m", "clearance min m",
)


def summary_rows(stats: AnalysisStats) -> list[list[str]]:
    """One row per scenario: overall error (mean +- std over trials, CI), gain, test, repeatability."""
    rows: list[list[str]] = []
    for o in stats.overview:
        s = o.scenario
        klt, kf = stats.error(s, Tracker.KLT).summary, stats.error(s, Tracker.KF).summary
        paired = stats.paired_for(s)
        traj = stats.trajectory_for(s).summary
        rows.append([
            s, str(o.n_trials), fmt_completion(o), fmt_mean_std(klt), fmt_ci(klt), fmt_mean_std(kf), fmt_ci(kf),
            fmt(paired.improvement.mean), fmt_p(paired.reported_pvalue),
            _yes_no(stats.plan_for(s).identical), fmt(traj.mean, 3), fmt(traj.max, 3), fmt_clearance(o),
        ])
    return rows


def fmt_clearance(o: ScenarioOverview) -> str:
    """The least executed clearance over the trials (m), '< margin/2' when a trial came closer."""
    if o.clearance_summary.n == 0:
        return NA
    low = o.trials_too_close
    return fmt(o.clearance_summary.min, 3) + (f" ({len(low)} < margin/2)" if low else "")


def summary_text(stats: AnalysisStats) -> str:
    """The terminal summary: one aligned row per scenario, then the notes."""
    if not stats.overview:
        return "no scenarios analysed"
    text = format_table(SUMMARY_HEADERS, summary_rows(stats), drop_order=(4, 6, 11, 10, 2))  # CIs, x-track
    legend = ("err %: eq. 5.14 error, mean +- std over trials of each trial's mean over the nodes it "
              "reached (CI of the geometric mean, log scale); KLT-KF pp: mean over trials of the paired "
              "difference (positive = KF better), p: paired t-test with the trial as the unit; x-track: "
              "cross-track deviation of executed paths from the first trial's; clearance min: the least "
              "executed clearance of the swept body over the trials (ground truth where known)")
    lines = textwrap.wrap(legend, width=100)
    lines += [wrapped for n in stats.notes()
              for wrapped in textwrap.wrap(f"note: {n}", width=100, subsequent_indent="      ")]
    return text + "\n\n" + "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# document blocks, rendered to Markdown and HTML


@dataclass(frozen=True)
class _Heading:
    text: str
    level: int = 2


@dataclass(frozen=True)
class _Para:
    text: str


@dataclass(frozen=True)
class _Table:
    headers: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class _Figure:
    rel_path: str
    abs_path: Path
    caption: str
    scenario: str | None
    name: str = ""


@dataclass(frozen=True)
class _Links:
    items: tuple[tuple[str, str], ...]
    """(label, relative path)"""


_Block = _Heading | _Para | _Table | _Figure | _Links


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> _Table:
    return _Table(tuple(headers), tuple(tuple(r) for r in rows))


def _node_rows(errors: Sequence[ErrorStat], scenario: str) -> list[list[str]]:
    by = {(e.tracker, e.node): e for e in errors if e.scenario == scenario}
    nodes = sorted({n for (_, n) in by if n is not None})
    rows = []
    for node in [*nodes, None]:
        klt, kf = by.get((Tracker.KLT.value, node)), by.get((Tracker.KF.value, node))
        start = kf is not None and not kf.scored
        rows.append([
            "overall" if node is None else (f"{node} (start, not scored)" if start else str(node)),
            NA if kf is None else str(kf.summary.n), NA if kf is None else str(kf.not_reached),
            *(c for e in (klt, kf) for c in (
                (NA, NA, NA) if e is None else (fmt_mean_std(e.summary), fmt_ci(e.summary), fmt_values(e.summary)))),
        ])
    return rows


NODE_HEADERS = ("node", "n", "not reached", "KLT mean +- std", "KLT 95% CI", "KLT trials (min / max if n >= 5)",
                "KF mean +- std", "KF 95% CI", "KF trials (min / max if n >= 5)")


def _paired_blocks(p: PairedComparison, o: ScenarioOverview) -> list[_Block]:
    """KF against KLT: the trials' own values first, then the tests over trials."""
    klt = dict(zip(p.trials, p.klt_trial_means, strict=True))
    kf = dict(zip(p.trials, p.kf_trial_means, strict=True))
    trial_rows = [[str(t), fmt_trial_completion(o, t), fmt(klt.get(t)), fmt(kf.get(t)),
                   NA if t not in klt else fmt(klt[t] - kf[t])] for t in o.trials]
    dz = NA if p.effect_dz is None else (
        fmt(p.effect_dz) + ("" if p.effect_dz_ci95_low is None
                            else f" [{fmt(p.effect_dz_ci95_low)}, {fmt(p.effect_dz_ci95_high)}]"))
    return [
        _Heading("KF over KLT, the trial as the unit", 3),
        _Para("Each trial's mean error over the nodes it reached is one sample; d = KLT - KF per trial "
              "(positive = KF better). Reported: the paired t-test over trials (the trials are the "
              "independent units; nodes of one trial share its run). The exact Wilcoxon signed-rank test "
              "over trials is listed as the assumption-free check (with n trials its smallest p is "
              "2 / 2^n, 0.25 for 3). d_z = mean(d) / sd(d) with its exact noncentral-t 95% CI. The "
              "within-trial permutation test flips KF/KLT labels node by node inside each trial: more "
              "power, but it asks whether KF and KLT differ on these runs, not on runs in general."),
        _table(["trial", "completion", "KLT mean %", "KF mean %", "KLT-KF pp"], trial_rows),
        _table(["trials", "node pairs", "KLT-KF mean pp", "95% CI pp", "relative %", "d_z [95% CI]",
                "t", "p (t, reported)", "W", "p (exact Wilcoxon)", "p (within-trial perm.)"],
               [[str(p.n_trials), str(p.n_pairs), fmt(p.improvement.mean), fmt_ci(p.improvement),
                 fmt(p.relative_improvement_pct, 1), dz, fmt(p.t_statistic), fmt_p(p.t_pvalue),
                 fmt(p.wilcoxon_statistic, 1), fmt_p(p.wilcoxon_pvalue), fmt_p(p.permutation_pvalue)]]),
    ]


def _blocks(tables: AnalysisTables, stats: AnalysisStats, figures: Sequence[_Figure],
            table_links: Sequence[tuple[str, str]]) -> list[_Block]:
    b: list[_Block] = [
        _Heading("sanav-replay analysis report", 1),
        _Para(f"{len(stats.overview)} scenario(s), {len(tables.runs)} run(s); sanav-replay {__version__}. "
              f"Error % is eq. 5.14: 100 * ||p_path - p_track|| / sqrt(U V) at each shape-aware path node. "
              f"Nodes a run stopped before are 'not reached': counted, never scored. The start node "
              f"(node {START_NODE}) is 0 by construction, since the plan begins at the robot: it is shown "
              f"in the per-node tables but left out of every mean, test and interval, and a trial that "
              f"reached no node past the start shows '{NA}'. The trial is the "
              f"experimental unit: error intervals are two-sided {stats.confidence:.0%} Student-t intervals on "
              f"the log scale over the trials (the CI of the geometric mean; errors cannot be negative), with "
              f"the trials' own values listed when fewer than 5; the reported KF-vs-KLT test is the "
              f"{_TEST_NAMES.get(stats.reported_test, stats.reported_test)} of the per-trial mean errors "
              f"(see each scenario for the other tests and why). Cross-track deviations are distances "
              f"of each executed (KF) sample to the first trial's executed path; they are autocorrelated "
              f"along the path, so they get no CI."),
        _Heading("Summary"),
        _table(SUMMARY_HEADERS, summary_rows(stats)),
    ]
    # Table 5.1 is a text table below (an image of it would be too wide for the page)
    b += [f for f in figures if f.scenario not in stats.scenarios]
    wide = heading_table(tables.headings)
    if not wide.empty:
        # one row per node, one column per scenario: fits the page however many nodes a path has
        tall = wide.T
        b += [_Heading("Heading change per node (Table 5.1)", 3),
              _table(["node", *map(str, tall.columns)],
                     [[str(i).replace("Node ", ""), *map(str, r)] for i, r in zip(
                         tall.index, tall.to_numpy().tolist(), strict=True)])]
    for o in stats.overview:
        s = o.scenario
        b += [_Heading(f"Scenario {s}"),
              _Para(f"Trials {', '.join(map(str, o.trials))} on a {o.map_size_m[0]:g} x {o.map_size_m[1]:g} m map"
                    + ("" if o.n_reached_goal is None else f"; {o.n_reached_goal} of {o.n_trials} reached the goal")
                    + "." + "".join(f" Note: {n}." for n in o.notes))]
        reasons = tables.no_path_reasons(s)
        if tables.never_planned(s):
            # nothing was planned or tracked along a path: say why and show the map, no empty tables
            b += [_Heading("No path", 3),
                  _Para("The planner found no feasible path for the robot"
                        + (f" in every trial: {reasons[0]}." if len(set(reasons)) == 1
                           else ": " + "; ".join(f"trial {t}: {r}" for t, r in zip(o.trials, reasons, strict=True)) + ".")
                        + " The map below shows the obstacles, the start, the goal and the gaps the planner "
                          "reports as too narrow (red, with their widths).")]
            b += [f for f in figures if f.scenario == s and f.name == f"{s}_paths"]
            continue
        if reasons:
            b.append(_Para(f"Note: {len(reasons)} of {o.n_trials} trials found no path: " + "; ".join(reasons) + "."))
        b += [_Heading("Error % per node (over the trials that reached the node; the start is not scored)", 3),
              _table(NODE_HEADERS, _node_rows(stats.errors, s))]
        b += _paired_blocks(stats.paired_for(s), o)
        p = stats.paired_for(s)
        if p.note:
            b.append(_Para(f"Note: {p.note}."))
        q = stats.plan_for(s)
        traj = [t for t in stats.trajectories if t.scenario == s]
        b += [_Heading("Repeatability", 3),
              _Para(f"Shape-aware plans identical across trials: {_yes_no(q.identical)}"
                    + (f" (differing trials: {', '.join(map(str, q.differing_trials))})" if q.differing_trials else "")
                    + f"; node counts {', '.join(map(str, q.node_counts)) or NA}"
                    + (f"; largest node offset {fmt(q.max_node_offset_m, 3)} m" if q.max_node_offset_m else "")
                    + "." + (f" Note: {q.note}." if q.note else "")),
              _table(["trial vs reference", "completion", "samples", "cross-track mean m", "std m", "max m"],
                     [[("all" if t.trial is None else str(t.trial)) + f" vs {t.reference_trial}",
                       fmt_trial_completion(o, t.trial) if t.trial is not None else fmt_completion(o),
                       str(t.summary.n), fmt(t.summary.mean, 4), fmt(t.summary.std, 4), fmt(t.summary.max, 4)]
                      for t in traj])]
        vel_rows = []
        for v in (v for v in stats.velocities if v.scenario == s and v.unit == VelocityUnit.M_S.value):
            per_frame = stats.velocity_for(s, VelocityUnit.M_PER_FRAME, v.trial).summary
            vel_rows.append(["all (trial means)" if v.trial is None else str(v.trial),
                             fmt_completion(o) if v.trial is None else fmt_trial_completion(o, v.trial),
                             str(v.summary.n),
                             fmt_mean_std(v.summary, 3), fmt_ci(v.summary, 3), fmt(v.summary.max, 3),
                             fmt_mean_std(per_frame, 4)])
        if o.clearance:
            c_sum = o.clearance_summary
            b += [_Heading("Executed clearance", 3),
                  _Para("Least distance of the robot's L x B body, swept along its trajectory, to any obstacle "
                        "or the map boundary (docs/clearance-report.md); the planner's rule asks for at least "
                        f"margin/2. Over the trials: mean {fmt(c_sum.mean, 3)} m, min {fmt(c_sum.min, 3)} m"
                        + (f"; trials {', '.join(map(str, o.trials_too_close))} came closer than margin/2"
                           if o.trials_too_close else "; every trial kept margin/2") + "."),
                  _table(["trial", "source", "closest m", "to", "at s", "margin/2 m", ">= margin/2"],
                         [[str(c.trial), c.source, fmt(c.clearance_m, 4), c.closest_to, fmt(c.t_s, 2),
                           fmt(c.required_m, 3), _yes_no(c.ok)] for c in o.clearance])]
        b += [_Heading("Velocity", 3),
              _table(["trial", "completion", "n", "mean +- std m/s", "95% CI m/s", "max m/s", "mean +- std m/frame"],
                     vel_rows)]
        b += [f for f in figures if f.scenario == s]
    # a scenario without any path has said why in its own section; its other notes are noise
    no_path = {o.scenario for o in stats.overview if tables.never_planned(o.scenario)}
    notes = [n for n in stats.notes() if n.split(" ", 1)[0].rstrip(":") not in no_path]
    if notes:
        b += [_Heading("Notes"), _Para(" ".join(f"{n}." for n in notes))]
    b += [_Heading("Data files"), _Links(tuple(table_links))]
    return b


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def _to_markdown(blocks: Sequence[_Block]) -> str:
    out: list[str] = []
    for blk in blocks:
        if isinstance(blk, _Heading):
            out.append("#" * blk.level + " " + blk.text)
        elif isinstance(blk, _Para):
            out.append(blk.text)
        elif isinstance(blk, _Table):
            out.append("| " + " | ".join(map(_md_escape, blk.headers)) + " |")
            out.append("|" + "|".join("---" for _ in blk.headers) + "|")
            out.extend("| " + " | ".join(map(_md_escape, r)) + " |" for r in blk.rows)
        elif isinstance(blk, _Figure):
            out.append(f"![{blk.caption}]({blk.rel_path})\n\n*{blk.caption}*")
        else:
            out.extend(f"- [{label}]({rel})" for label, rel in blk.items)
        out.append("")
    return "\n".join(out)


_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.85em; max-width: 100%; }
th, td { border: 1px solid #ccc; padding: 3px 6px; text-align: right; }
th { white-space: normal; vertical-align: bottom; } td { white-space: nowrap; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-style: italic; color: #555; }
"""


def _to_html(blocks: Sequence[_Block], title: str) -> str:
    e = html.escape
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           f"<title>{e(title)}</title><style>{_CSS}</style></head><body>"]
    for blk in blocks:
        if isinstance(blk, _Heading):
            out.append(f"<h{blk.level}>{e(blk.text)}</h{blk.level}>")
        elif isinstance(blk, _Para):
            out.append(f"<p>{e(blk.text)}</p>")
        elif isinstance(blk, _Table):
            out.append("<table><thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in blk.headers) + "</tr></thead><tbody>")
            out.extend("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in blk.rows)
            out.append("</tbody></table>")
        elif isinstance(blk, _Figure):
            data = base64.b64encode(blk.abs_path.read_bytes()).decode("ascii")
            out.append(f'<figure><img alt="{e(blk.caption)}" src="data:image/png;base64,{data}">'
                       f"<figcaption>{e(blk.caption)}</figcaption></figure>")
        else:
            out.append("<ul>" + "".join(f'<li><a href="{e(rel)}">{e(label)}</a></li>' for label, rel in blk.items)
                       + "</ul>")
    out.append("</body></html>")
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------
# writing


def _write_table(df: pd.DataFrame, stem: Path, *, index: bool = False) -> tuple[Path, Path]:
    csv, parquet = stem.with_suffix(".csv"), stem.with_suffix(".parquet")
    df.to_csv(csv, index=index)
    df.to_parquet(parquet, index=index)
    return csv, parquet


def write_report(out_dir: Path | str, tables: AnalysisTables, stats: AnalysisStats,
                 figures: Sequence[FigureFile] = ()) -> ReportFiles:
    """Write CSV + Parquet of every table and statistic, stats.json, report.md and report.html.

    Figures are PNGs already rendered (``analysis.figures.render_figures``); any outside
    ``out_dir/figures`` are copied in. Raises BadInputError if a figure file does not exist.
    """
    out = Path(out_dir).resolve()
    tdir, fdir = out / "tables", out / "figures"
    tdir.mkdir(parents=True, exist_ok=True)
    fdir.mkdir(parents=True, exist_ok=True)

    csvs: list[Path] = []
    parquets: list[Path] = []
    links: list[tuple[str, str]] = []
    named: list[tuple[str, pd.DataFrame, bool]] = [(t.value, df, False) for t, df in tables.as_dict().items()]
    named += [(name, df, False) for name, df in stats.to_frames().items()]
    wide = heading_table(tables.headings)
    named.append(("table_5_1", wide, True))
    for name, df, index in named:
        csv, parquet = _write_table(df, tdir / name, index=index)
        csvs.append(csv)
        parquets.append(parquet)
        links.append((f"{name} (CSV)", f"tables/{csv.name}"))
        links.append((f"{name} (Parquet)", f"tables/{parquet.name}"))
    stats_json = out / "stats.json"
    stats_json.write_text(stats.to_json(), encoding="utf-8")
    links.insert(0, ("all statistics (JSON)", stats_json.name))

    fig_blocks: list[_Figure] = []
    fig_paths: list[Path] = []
    for f in figures:
        src = Path(f.path).resolve()
        if not src.is_file():
            raise BadInputError(f"figure {f.name} is missing: {src}", hint="render the figures before the report")
        dst = fdir / src.name
        if src != dst:
            shutil.copyfile(src, dst)
        fig_paths.append(dst)
        fig_blocks.append(_Figure(f"figures/{dst.name}", dst, f.caption, f.scenario, f.name))

    blocks = _blocks(tables, stats, fig_blocks, links)
    md = out / "report.md"
    md.write_text(_to_markdown(blocks), encoding="utf-8")
    page = out / "report.html"
    page.write_text(_to_html(blocks, "sanav-replay analysis report"), encoding="utf-8")
    return ReportFiles(out, md, page, stats_json, tuple(csvs), tuple(parquets), tuple(fig_paths))
