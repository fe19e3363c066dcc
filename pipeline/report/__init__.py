"""``armtrack report``: the report's data, its figures, its HTML page, and the folder they are written to.
"""

from armtrack.pipeline.report.write import ReportResult, report_file

__all__ = ["ReportResult", "report_file"]
