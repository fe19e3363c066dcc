"""``armtrack report FILE -o DIR``: PNG figures, summary.csv/json and one self-contained HTML page.

The directory appears complete or not at all: everything is written into a temporary folder
beside it and renamed at the end. An existing report folder of the same name is replaced; any
other existing folder is left alone and refused.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import tempfile
from dataclasses import dataclass

from armtrack.errors import ArmtrackError
from armtrack.formats.io_faults import io_fault
from armtrack.pipeline.report.data import read_report_data
from armtrack.pipeline.report.figures import all_figures, load_in_background
from armtrack.pipeline.report.page import report_page, summary_rows
from armtrack.pipeline.batch.stages import REPORT_MARKER as MARKER

PAPER = {  # Zhang et al. 2010, section 5 (Figs. 6-7): the published headline
    "epsilon_raw_peak_g": "about 0.7 g",
    "epsilon_compensated_peak_g": "within 0.1 g",
    "observation_error_raw_peak_deg": {"upper_arm": "about 20 deg", "forearm": "about 50 deg"},
}


@dataclass
class ReportResult:
    directory: str
    figures: list[str]
    summary: dict

    def to_text(self) -> str:
        lines = [f"report: {os.path.join(self.directory, 'index.html')} ({len(self.figures)} figures)"]
        for seg, row in self.summary["segments"].items():
            eps = f"peak |epsilon| {row['epsilon_raw_peak_g']:.2f} g raw"
            if "epsilon_compensated_peak_g" in row:
                eps += f" -> {row['epsilon_compensated_peak_g']:.3f} g compensated"
            obs = ""
            if "observation_error_raw_peak_deg" in row:
                obs = f"; accelerometer attitude error peak {row['observation_error_raw_peak_deg']:.1f} deg raw"
                if "observation_error_compensated_peak_deg" in row:
                    obs += f" -> {row['observation_error_compensated_peak_deg']:.1f} deg compensated"
            lines.append(f"{seg}: {eps}{obs}")
        return "\n".join(lines)


def _replace_directory(tmp: str, target: str) -> None:
    if os.path.exists(target):
        if not os.path.isdir(target) or not os.path.exists(os.path.join(target, MARKER)):
            raise ArmtrackError(f"{target} exists and is not an armtrack report folder: choose another -o")
        shutil.rmtree(target)
    os.replace(tmp, target)


def report_file(source, directory: str, pdf: bool = False, truth=(), segment_map=()) -> ReportResult:
    """Write the report of ``source`` (a fused or kinematics file) into ``directory``.

    truth, segment_map: ``--truth`` and ``--segment`` values, as :func:`read_report_data` takes them.
    """
    loading = load_in_background()
    data = read_report_data(source, truth, segment_map)
    loading.join()
    figures = all_figures(data)
    target = os.path.abspath(directory)
    parent = os.path.dirname(target)
    if not os.path.isdir(parent):
        raise ArmtrackError(f"cannot write {directory}: folder {parent} does not exist")
    if os.path.exists(target) and (not os.path.isdir(target) or not os.path.exists(os.path.join(target, MARKER))):
        raise ArmtrackError(f"{directory} exists and is not an armtrack report folder: choose another -o")
    try:
        tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(target)}.", dir=parent)
    except OSError as e:
        raise io_fault(e, directory) from None
    try:
        for name, png in figures.items():
            with open(os.path.join(tmp, f"{name}.png"), "wb") as f:
                f.write(png)
        with open(os.path.join(tmp, "summary.json"), "w") as f:
            json.dump(data.summary, f, indent=2, default=float)
        with open(os.path.join(tmp, "summary.csv"), "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["scope", "quantity", "value"])
            w.writerows(summary_rows(data.summary))
        with open(os.path.join(tmp, "index.html"), "w") as f:
            f.write(report_page(data, figures))
        if pdf:
            _write_pdf(os.path.join(tmp, "report.pdf"), figures)
        open(os.path.join(tmp, MARKER), "w").close()
        os.chmod(tmp, 0o755)
        _replace_directory(tmp, target)
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, OSError):
            raise io_fault(e, directory) from None
        raise
    return ReportResult(directory, list(figures), data.summary)


def _write_pdf(path: str, figures: dict[str, bytes]) -> None:
    """Every figure on a page of its own (matplotlib's PDF backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    with PdfPages(path) as pdf:
        for name, png in figures.items():
            img = mpimg.imread(io.BytesIO(png), format="png")
            fig = plt.figure(figsize=(img.shape[1] / 110, img.shape[0] / 110))
            fig.figimage(img)
            pdf.savefig(fig)
            plt.close(fig)


def run_report(source: str, target: str, options: dict) -> tuple[str, dict]:
    """The report stage of a batch (armtrack.pipeline.batch.stages): its text, and its summary's figures."""
    result = report_file(source, target, **options)
    return result.to_text(), summary_figures(result.summary)


def summary_figures(summary: dict) -> dict:
    """A report summary's error figures (against truth, where the recording has it) and peaks."""
    figures = {}
    for seg, row in summary.get("segments", {}).items():
        for key, value in row.items():
            if key.endswith(("_peak_g", "_peak_deg", "_rmse_deg")):
                figures[f"{seg}.{key}"] = value
    for scope in ("positions", "joints"):
        for name, row in summary.get(scope, {}).items():
            if isinstance(row, dict):
                for key, value in row.items():
                    if key.startswith(("rmse", "peak")):
                        figures[f"{name}.{key}"] = value
    return figures
