"""Analysis: pure functions of result Datasets. `_metrics` (per-follower metrics over an
analysis window, MetricWarning for what the data cannot tell), `_report` (the comparison's
tables, findings and report.md)."""
