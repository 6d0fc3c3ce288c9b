"""Analysis of recorded runs: per-run metrics, repeatability statistics, figures and reports.

Modules: ``tables`` (tidy table schemas), ``metrics`` (per-run metrics), ``stats``
(statistics over trials), ``figures`` (PNG figures), ``report`` (CSV/Parquet/Markdown/HTML).
"""
