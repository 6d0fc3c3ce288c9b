"""The analysis package's tidy tables: one schema per table, validators and builders.

Five tables flow from the per-run metrics into the statistics, figures and reports. Every
table is a pandas DataFrame in long ("tidy") form, one observation a row:

- ``node_errors``: run x node x tracker -- the eq. 5.14 error at each shape-aware path node
  (node 0, the start, is 0 by construction and never scored: ``START_NODE``, ``scored_mask``);
- ``frames``: run x frame -- tracked and true positions, velocity, tracker status;
- ``paths``: run x path kind x sample -- planned, smoothed, executed and true paths;
- ``headings``: scenario x node -- the signed heading change at each node (Table 5.1);
- ``runs``: one row per run -- scenario, trial, seed, map size and run facts.

All positions are in the floor frame (origin at the map's lower-left corner, x along the
map length U, y along its breadth V), in metres. Column names live in the ``*Col`` enums
below and nowhere else; code refers to ``NodeErrorsCol.ERROR_PCT``, never to a literal.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
import pandas as pd

from sanav_replay.errors import BadInputError


class TableName(StrEnum):
    """The five input tables (also their file stems in reports)."""

    NODE_ERRORS = "node_errors"
    FRAMES = "frames"
    PATHS = "paths"
    HEADINGS = "headings"
    RUNS = "runs"


class Tracker(StrEnum):
    """Which track an error belongs to: raw KLT, or the Kalman-filtered KLT track."""

    KLT = "klt"
    KF = "kf"


class PathKind(StrEnum):
    """Kinds of path stored in the ``paths`` table."""

    ASTAR = "astar"
    """The plain 8-connected A* plan (cell centroids)."""
    SHAPE_AWARE = "shape_aware"
    """The shape-aware plan (cell centroids): the nodes of eq. 5.14 and Table 5.1."""
    SMOOTHED = "smoothed"
    """The spline-smoothed shape-aware plan that the controller follows."""
    EXECUTED_KF = "executed_kf"
    """The executed trajectory as estimated by the Kalman filter."""
    TRUTH = "truth"
    """The simulator's ground-truth trajectory (absent for real camera runs)."""


class TrackStatus(StrEnum):
    """Tracker status of a frame."""

    OK = "ok"
    LOST = "lost"
    REDETECTED = "redetected"


class NodeErrorsCol(StrEnum):
    RUN_ID = "run_id"
    SCENARIO = "scenario"
    TRIAL = "trial"
    TRACKER = "tracker"
    NODE = "node"
    NODE_X_M = "node_x_m"
    NODE_Y_M = "node_y_m"
    TRACK_X_M = "track_x_m"
    TRACK_Y_M = "track_y_m"
    ERROR_PCT = "error_pct"
    ERROR_M = "error_m"
    REACHED = "reached"


START_NODE = 0
"""The path node the robot starts on. The shape-aware plan begins at the robot's tracked
position, so its eq. 5.14 error is 0 by construction: it is shown (per-node tables, figures)
but scored nowhere (no mean, test or interval counts it; see :func:`scored_mask`)."""


def scored_mask(node_errors: pd.DataFrame) -> pd.Series:
    """Rows of a node_errors table that count in statistics: reached nodes except the start.

    Tables without the ``reached`` column count every node they hold (still not the start)."""
    mask = node_errors[NodeErrorsCol.NODE] != START_NODE
    if NodeErrorsCol.REACHED.value in node_errors.columns:
        mask &= node_errors[NodeErrorsCol.REACHED].astype(bool)
    return mask


class FramesCol(StrEnum):
    RUN_ID = "run_id"
    SCENARIO = "scenario"
    TRIAL = "trial"
    FRAME = "frame"
    T_S = "t_s"
    KLT_X_M = "klt_x_m"
    KLT_Y_M = "klt_y_m"
    KF_X_M = "kf_x_m"
    KF_Y_M = "kf_y_m"
    TRUTH_X_M = "truth_x_m"
    TRUTH_Y_M = "truth_y_m"
    VELOCITY_M_PER_FRAME = "velocity_m_per_frame"
    VELOCITY_M_S = "velocity_m_s"
    STATUS = "status"
    CLEARANCE_M = "clearance_m"


class PathsCol(StrEnum):
    RUN_ID = "run_id"
    SCENARIO = "scenario"
    TRIAL = "trial"
    KIND = "kind"
    SEQ = "seq"
    X_M = "x_m"
    Y_M = "y_m"


class HeadingsCol(StrEnum):
    SCENARIO = "scenario"
    NODE = "node"
    HEADING_CHANGE_DEG = "heading_change_deg"
    LABEL = "label"


class RunsCol(StrEnum):
    RUN_ID = "run_id"
    SCENARIO = "scenario"
    TRIAL = "trial"
    SEED = "seed"
    MAP_U_M = "map_u_m"
    MAP_V_M = "map_v_m"
    PLAN_IDENTICAL_TO_FIRST = "plan_identical_to_first"
    REACHED_GOAL = "reached_goal"
    N_FRAMES = "n_frames"
    DURATION_S = "duration_s"
    NODES_REACHED = "nodes_reached"
    NODES_TOTAL = "nodes_total"
    NO_PATH_REASON = "no_path_reason"
    CLEARANCE_M = "closest_clearance_m"
    CLEARANCE_TO = "closest_to"
    CLEARANCE_T_S = "closest_t_s"
    CLEARANCE_SOURCE = "clearance_source"
    CLEARANCE_REQUIRED_M = "clearance_required_m"


@dataclass(frozen=True)
class ColumnSpec:
    """One column: its name, value kind ('str', 'int', 'float', 'bool'), and meaning with units."""

    name: str
    kind: str
    doc: str
    required: bool = True
    allowed: tuple[str, ...] | None = None
    """For 'str' columns with a closed vocabulary: the allowed values."""
    nullable: bool = False
    """For 'float' columns: NaN allowed (e.g. truth unknown). Other kinds never hold NaN."""


@dataclass(frozen=True)
class TableSchema:
    """A table's columns in their canonical order. Extra columns are kept, not checked."""

    name: TableName
    columns: tuple[ColumnSpec, ...]
    row: str
    """What one row is, e.g. 'run x node x tracker'."""

    @property
    def column_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)

    @property
    def required(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns if c.required)


def _c(name: str, kind: str, doc: str, **kw: Any) -> ColumnSpec:
    return ColumnSpec(name=str(name), kind=kind, doc=doc, **kw)


_RUN_KEYS = (
    _c(NodeErrorsCol.RUN_ID, "str", "run identifier, unique over all runs"),
    _c(NodeErrorsCol.SCENARIO, "str", "scenario name (e.g. case1)"),
    _c(NodeErrorsCol.TRIAL, "int", "trial number within the scenario"),
)

SCHEMAS: Mapping[TableName, TableSchema] = {
    TableName.NODE_ERRORS: TableSchema(
        TableName.NODE_ERRORS,
        (
            *_RUN_KEYS,
            _c(NodeErrorsCol.TRACKER, "str", "track the error belongs to", allowed=tuple(Tracker)),
            _c(NodeErrorsCol.NODE, "int", "0-based index of the node along the shape-aware path"),
            _c(NodeErrorsCol.NODE_X_M, "float", "node position x, floor frame, m"),
            _c(NodeErrorsCol.NODE_Y_M, "float", "node position y, floor frame, m"),
            _c(NodeErrorsCol.TRACK_X_M, "float", "tracked position at the node x, m", nullable=True),
            _c(NodeErrorsCol.TRACK_Y_M, "float", "tracked position at the node y, m", nullable=True),
            _c(NodeErrorsCol.ERROR_PCT, "float",
               "eq. 5.14: 100 * ||p_path - p_track|| / sqrt(U * V), percent", nullable=True),
            _c(NodeErrorsCol.ERROR_M, "float", "||p_path - p_track||, m", nullable=True),
            _c(NodeErrorsCol.REACHED, "bool",
               "the run got as far as the node; errors of nodes not reached are NaN (never scored)",
               required=False),
        ),
        row="run x node x tracker",
    ),
    TableName.FRAMES: TableSchema(
        TableName.FRAMES,
        (
            *_RUN_KEYS,
            _c(FramesCol.FRAME, "int", "0-based frame index within the run"),
            _c(FramesCol.T_S, "float", "capture time since the run's first frame, s"),
            _c(FramesCol.KLT_X_M, "float", "KLT track x, m", nullable=True),
            _c(FramesCol.KLT_Y_M, "float", "KLT track y, m", nullable=True),
            _c(FramesCol.KF_X_M, "float", "Kalman-filtered track x, m", nullable=True),
            _c(FramesCol.KF_Y_M, "float", "Kalman-filtered track y, m", nullable=True),
            _c(FramesCol.TRUTH_X_M, "float", "true position x, m (NaN when unknown)", nullable=True),
            _c(FramesCol.TRUTH_Y_M, "float", "true position y, m (NaN when unknown)", nullable=True),
            _c(FramesCol.VELOCITY_M_PER_FRAME, "float",
               "displacement between this and the previous frame, m/frame", nullable=True),
            _c(FramesCol.VELOCITY_M_S, "float", "the same displacement over the frame interval, m/s",
               nullable=True),
            _c(FramesCol.STATUS, "str", "tracker status", allowed=tuple(TrackStatus)),
            _c(FramesCol.CLEARANCE_M, "float",
               "executed clearance of the L x B body at the frame's pose (obstacles and boundary), m",
               nullable=True, required=False),
        ),
        row="run x frame",
    ),
    TableName.PATHS: TableSchema(
        TableName.PATHS,
        (
            *_RUN_KEYS,
            _c(PathsCol.KIND, "str", "which path", allowed=tuple(PathKind)),
            _c(PathsCol.SEQ, "int", "0-based sample index along the path"),
            _c(PathsCol.X_M, "float", "sample x, floor frame, m"),
            _c(PathsCol.Y_M, "float", "sample y, floor frame, m"),
        ),
        row="run x path kind x sample",
    ),
    TableName.HEADINGS: TableSchema(
        TableName.HEADINGS,
        (
            _c(HeadingsCol.SCENARIO, "str", "scenario name"),
            _c(HeadingsCol.NODE, "int", "0-based node index along the shape-aware path"),
            _c(HeadingsCol.HEADING_CHANGE_DEG, "float", "signed heading change at the node, deg, CCW positive"),
            _c(HeadingsCol.LABEL, "str", "Table 5.1 label: '13 CCW', '45 CW' or '0'"),
        ),
        row="scenario x node",
    ),
    TableName.RUNS: TableSchema(
        TableName.RUNS,
        (
            *_RUN_KEYS,
            _c(RunsCol.SEED, "int", "simulator seed (or -1 for a real camera run)", required=False),
            _c(RunsCol.MAP_U_M, "float", "map length U along x, m"),
            _c(RunsCol.MAP_V_M, "float", "map breadth V along y, m"),
            _c(RunsCol.PLAN_IDENTICAL_TO_FIRST, "bool",
               "the run's shape-aware plan equals the scenario's first trial's", required=False),
            _c(RunsCol.REACHED_GOAL, "bool", "the run ended at the goal", required=False),
            _c(RunsCol.N_FRAMES, "int", "number of camera frames", required=False),
            _c(RunsCol.DURATION_S, "float", "run duration, s", required=False),
            _c(RunsCol.NODES_REACHED, "int", "shape-aware path nodes the run got as far as", required=False),
            _c(RunsCol.NODES_TOTAL, "int", "nodes of the run's shape-aware path", required=False),
            _c(RunsCol.NO_PATH_REASON, "str", "why the planner found no path ('' when it found one)",
               required=False),
            _c(RunsCol.CLEARANCE_M, "float", "least distance of the swept body to any obstacle or the boundary, m",
               nullable=True, required=False),
            _c(RunsCol.CLEARANCE_TO, "str", "what it came closest to: 'obstacle <id>' or 'boundary'", required=False),
            _c(RunsCol.CLEARANCE_T_S, "float", "time of the closest approach since the first frame, s",
               nullable=True, required=False),
            _c(RunsCol.CLEARANCE_SOURCE, "str", "ground_truth, kf_track or '' (unknown)", required=False),
            _c(RunsCol.CLEARANCE_REQUIRED_M, "float", "the clearance to keep, planner.margin_m / 2, m",
               required=False),
        ),
        row="run",
    ),
}


def _bad(table: str, what: str, schema: TableSchema) -> BadInputError:
    return BadInputError(
        f"{table} table: {what}",
        hint=f"one row per {schema.row}; columns {', '.join(schema.column_names)}",
    )


def validate_table(df: pd.DataFrame, name: TableName | str) -> pd.DataFrame:
    """Check ``df`` against its schema and return a copy with canonical dtypes and column order.

    Raises BadInputError naming the missing columns, a column with values of the wrong kind,
    NaN in a non-nullable column, or values outside a closed vocabulary. Extra columns are kept
    after the schema's columns.
    """
    table = TableName(name)
    schema = SCHEMAS[table]
    if not isinstance(df, pd.DataFrame):
        raise _bad(table, f"expected a pandas DataFrame, got {type(df).__name__}", schema)
    missing = [c for c in schema.required if c not in df.columns]
    if missing:
        raise _bad(table, f"missing columns {', '.join(missing)}", schema)
    out = df.copy()
    for spec in schema.columns:
        if spec.name not in out.columns:
            continue
        out[spec.name] = _coerce(out[spec.name], spec, table, schema)
    ordered = [c for c in schema.column_names if c in out.columns]
    extra = [c for c in out.columns if c not in ordered]
    return out[ordered + extra].reset_index(drop=True)


def _coerce(col: pd.Series, spec: ColumnSpec, table: TableName, schema: TableSchema) -> pd.Series:
    if spec.kind == "float":
        values = pd.to_numeric(col, errors="coerce")
        bad = values.isna() & col.notna()
        if bad.any():
            raise _bad(table, f"column {spec.name} must be numeric, got {col[bad].iloc[0]!r}", schema)
        values = values.astype(float)
        if not spec.nullable and values.isna().any():
            raise _bad(table, f"column {spec.name} holds NaN in {int(values.isna().sum())} rows", schema)
        return values
    if col.isna().any():
        raise _bad(table, f"column {spec.name} holds missing values in {int(col.isna().sum())} rows", schema)
    if spec.kind == "int":
        values = pd.to_numeric(col, errors="coerce")
        if values.isna().any() or not np.all(np.mod(values.to_numpy(dtype=float), 1.0) == 0.0):
            raise _bad(table, f"column {spec.name} must hold integers", schema)
        return values.astype(np.int64)
    if spec.kind == "bool":
        if col.dtype != bool and not set(col.unique()) <= {True, False}:
            raise _bad(table, f"column {spec.name} must hold booleans", schema)
        return col.astype(bool)
    values = col.astype(str)
    if spec.allowed is not None:
        unknown = sorted(set(values.unique()) - set(spec.allowed))
        if unknown:
            raise _bad(
                table,
                f"column {spec.name} has unknown values {', '.join(unknown)} "
                f"(allowed: {', '.join(spec.allowed)})",
                schema,
            )
    return values


def empty_table(name: TableName | str) -> pd.DataFrame:
    """A table with the schema's columns, canonical dtypes and no rows."""
    schema = SCHEMAS[TableName(name)]
    dtypes = {"str": object, "int": np.int64, "float": float, "bool": bool}
    return pd.DataFrame({c.name: pd.Series([], dtype=dtypes[c.kind]) for c in schema.columns})


def make_table(name: TableName | str, columns: Mapping[str, Any]) -> pd.DataFrame:
    """Build a validated table from columns: arrays of one common length, or scalars broadcast.

    Example: ``make_table(TableName.PATHS, {"run_id": "r1", "scenario": "case1", "trial": 1,
    "kind": "astar", "seq": np.arange(n), "x_m": xy[:, 0], "y_m": xy[:, 1]})``.
    """
    table = TableName(name)
    lengths = {k: len(v) for k, v in columns.items() if np.ndim(v) > 0}
    if len(set(lengths.values())) > 1:
        raise _bad(table, f"columns have different lengths {lengths}", SCHEMAS[table])
    n = next(iter(lengths.values()), 1)
    data = {k: (list(v) if np.ndim(v) > 0 else [v] * n) for k, v in columns.items()}
    return validate_table(pd.DataFrame(data), table)


def concat_tables(name: TableName | str, parts: Iterable[pd.DataFrame]) -> pd.DataFrame:
    """Concatenate validated parts of one table (e.g. one per run); no parts gives an empty table."""
    table = TableName(name)
    frames = [validate_table(p, table) for p in parts]
    frames = [f for f in frames if len(f)]
    if not frames:
        return empty_table(table)
    return validate_table(pd.concat(frames, ignore_index=True), table)


def heading_label(heading_change_deg: float) -> str:
    """Table 5.1's label of a signed heading change: '13 CCW' (positive), '45 CW' or '0'
    (whole degrees; the planning package owns the notation)."""
    from sanav_replay.planning.grid import format_heading_change

    if not math.isfinite(heading_change_deg):
        raise BadInputError(f"heading change {heading_change_deg} deg is not finite")
    return format_heading_change(heading_change_deg)


def headings_table(scenario: str, heading_change_deg: Sequence[float] | np.ndarray,
                   nodes: Sequence[int] | np.ndarray | None = None) -> pd.DataFrame:
    """The headings table of one scenario from its per-node signed heading changes (deg, CCW +).

    ``nodes`` defaults to 0..N-1 along the shape-aware path.
    """
    changes = np.asarray(heading_change_deg, dtype=float).reshape(-1)
    node_idx = np.arange(changes.size) if nodes is None else np.asarray(nodes, dtype=np.int64)
    return make_table(TableName.HEADINGS, {
        HeadingsCol.SCENARIO: scenario,
        HeadingsCol.NODE: node_idx,
        HeadingsCol.HEADING_CHANGE_DEG: changes,
        HeadingsCol.LABEL: [heading_label(float(d)) for d in changes],
    })


@dataclass(frozen=True, eq=False)
class AnalysisTables:
    """The five tables of one analysis, validated on construction (canonical dtypes and order)."""

    node_errors: pd.DataFrame
    frames: pd.DataFrame
    paths: pd.DataFrame
    headings: pd.DataFrame
    runs: pd.DataFrame

    def __post_init__(self) -> None:
        for table in TableName:
            object.__setattr__(self, table.value, validate_table(getattr(self, table.value), table))
        self._check_keys()

    def _check_keys(self) -> None:
        """Every run referenced by a per-run table has a row in ``runs`` (so its map size is known)."""
        known = set(self.runs[RunsCol.RUN_ID])
        dup = self.runs[RunsCol.RUN_ID][self.runs[RunsCol.RUN_ID].duplicated()]
        if len(dup):
            raise _bad(TableName.RUNS, f"run_id {dup.iloc[0]!r} appears twice", SCHEMAS[TableName.RUNS])
        for table in (TableName.NODE_ERRORS, TableName.FRAMES, TableName.PATHS):
            unknown = sorted(set(getattr(self, table.value)[NodeErrorsCol.RUN_ID]) - known)
            if unknown:
                raise BadInputError(
                    f"{table} table: runs {', '.join(map(str, unknown[:5]))} have no row in the runs table",
                    hint="build the runs table from the same logs as the per-run tables",
                )

    @classmethod
    def empty(cls) -> AnalysisTables:
        return cls(**{t.value: empty_table(t) for t in TableName})

    def as_dict(self) -> dict[TableName, pd.DataFrame]:
        return {t: getattr(self, t.value) for t in TableName}

    def scenarios(self) -> tuple[str, ...]:
        """Scenario names in the order they first appear in ``runs``."""
        return tuple(dict.fromkeys(self.runs[RunsCol.SCENARIO]))

    def trials(self, scenario: str) -> tuple[int, ...]:
        """A scenario's trial numbers, ascending."""
        runs = self.runs[self.runs[RunsCol.SCENARIO] == scenario]
        return tuple(sorted(int(t) for t in runs[RunsCol.TRIAL]))

    def no_path_reasons(self, scenario: str) -> list[str]:
        """The no-path reason of each trial of the scenario that had one (trial order)."""
        runs = self.runs[self.runs[RunsCol.SCENARIO] == scenario].sort_values(RunsCol.TRIAL.value)
        if RunsCol.NO_PATH_REASON.value not in runs.columns:
            return []
        return [str(r) for r in runs[RunsCol.NO_PATH_REASON.value] if str(r)]

    def never_planned(self, scenario: str) -> bool:
        """Every trial of the scenario found no path (its report section is the map and why)."""
        return len(self.no_path_reasons(scenario)) == len(self.trials(scenario)) > 0

    def map_size_m(self, scenario: str) -> tuple[float, float]:
        """(U, V) of a scenario's map in metres, from its first run."""
        runs = self.runs[self.runs[RunsCol.SCENARIO] == scenario]
        if runs.empty:
            raise BadInputError(f"scenario {scenario!r} has no runs",
                                hint=f"known scenarios: {', '.join(self.scenarios())}")
        return float(runs[RunsCol.MAP_U_M].iloc[0]), float(runs[RunsCol.MAP_V_M].iloc[0])

    @staticmethod
    def concat(*batches: AnalysisTables) -> AnalysisTables:
        """Join the tables of several batches (disjoint run ids); headings are de-duplicated."""
        merged = {t.value: concat_tables(t, (getattr(b, t.value) for b in batches)) for t in TableName}
        merged[TableName.HEADINGS.value] = merged[TableName.HEADINGS.value].drop_duplicates(
            subset=[HeadingsCol.SCENARIO, HeadingsCol.NODE], keep="first", ignore_index=True)
        return AnalysisTables(**merged)
