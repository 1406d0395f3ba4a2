"""Reports, figures and 3-D views made from recordings (I/O at the edges of the pipeline).

``render_report(paths, out_dir, ablation=...)`` writes report.md, report.html, tables/*.csv
and figures/*.png; ``save_view`` / ``spawn_view`` build a rerun recording of a session.
"""

from __future__ import annotations

from comgrasp.reports.output import render_report, write_report
from comgrasp.reports.provenance import Provenance, collect_provenance
from comgrasp.reports.render import Report, ReportOptions, build_report
from comgrasp.reports.view import ViewSummary, save_view, spawn_view

__all__ = [
    "Provenance",
    "Report",
    "ReportOptions",
    "ViewSummary",
    "build_report",
    "collect_provenance",
    "render_report",
    "save_view",
    "spawn_view",
    "write_report",
]
