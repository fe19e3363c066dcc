"""The stages a batch runs, each as one call on local paths: what it writes, what it prints,
and the figures its row of the batch summary carries.

A stage is named by a string (``"fuse"``) so that a task crosses to a Dask worker as a few
bytes, and the worker imports only that stage's module.
"""

from __future__ import annotations

import importlib
import json
import os
from dataclasses import dataclass, field

from armtrack.errors import ArmtrackError


@dataclass(frozen=True)
class Stage:
    """How a batch runs one command.

    name: the command (``calibrate apply`` too); suffix: the output's name after the input's stem
    (``""``: a folder); mcap: the output is an MCAP file; marker: the file a complete output folder
    holds (written last); inputs: the option names that are files the stage reads (staged on the
    worker when they are URLs); runner: ``module:function`` of the call below; local_options: the
    options only a run here takes (extra outputs), refused in a batch, and the command-line names
    they go by (a run here may also take ``progress``, which a batch leaves out); page:
    ``module:function`` writing a page for the batch's folder (the study page), or None.
    """

    name: str
    suffix: str
    runner: str
    mcap: bool = False
    marker: str | None = None
    inputs: tuple[str, ...] = ()
    local_options: dict = field(default_factory=dict)
    page: str | None = None

    def call(self, source: str, target: str, options: dict) -> tuple[str, dict]:
        """Run the stage on local paths: (the text it prints, its figures)."""
        return _resolve(self.runner)(source, target, options)

    def page_writer(self):
        """``page(folder, outcomes)``: the batch's page."""
        return _resolve(self.page)


def _resolve(reference: str):
    module, function = reference.split(":")
    return getattr(importlib.import_module(module), function)


def run_fuse(source: str, target: str, options: dict) -> tuple[str, dict]:
    from armtrack.pipeline.fuse import fuse_file

    report = fuse_file(source, target, **options)  # a run here may add progress=
    figures = {}
    for seg, d in report.segments.items():
        figures[f"{seg}.samples"] = d["samples"]
        figures[f"{seg}.epsilon_raw_peak_g"] = d["eps_raw_peak_g"]
        if d.get("eps_comp_peak_g") is not None:
            figures[f"{seg}.epsilon_compensated_peak_g"] = d["eps_comp_peak_g"]
        if d.get("magnetometer_used") is not None:
            figures[f"{seg}.magnetometer_used"] = d["magnetometer_used"]
    return report.to_text(), figures


def run_kinematics(source: str, target: str, options: dict) -> tuple[str, dict]:
    from armtrack.pipeline.kinematics import kinematics_file

    options = dict(options)
    exports = {kind: options.pop(kind, None) for kind in ("csv", "sto", "trc")}
    report = kinematics_file(source, target, exports=exports, **options)
    return report.to_text(), {"samples": report.samples}


def run_apply(source: str, target: str, options: dict) -> tuple[str, dict]:
    from armtrack.pipeline.calibrate.run import apply_file

    counts = apply_file(source, target, **options)
    return "\n".join(f"{topic}: {n} messages" for topic, n in counts.items()), {f"{t}.messages": n for t, n in counts.items()}


def run_evaluate(source: str, target: str | None, options: dict) -> tuple[str, dict]:
    """The evaluation's table (its JSON with ``as_json``), and its figures written as JSON to
    ``target`` (atomically; None: not written)."""
    from armtrack.formats.output import atomic_output
    from armtrack.pipeline.evaluate import evaluate_file

    options = dict(options)
    as_json = options.pop("as_json", False)
    ev = evaluate_file(source, **options)
    text = ev.to_json()
    if target:
        with atomic_output(target) as f:
            f.write(text.encode())
    figures = {}
    for topic, row in json.loads(text).items():
        if isinstance(row, dict) and topic != "joints":
            for key in ("total_rmse_deg", "total_peak_deg", "rmse_m", "peak_m"):
                if row.get(key) is not None:
                    figures[f"{topic}.{key}"] = row[key]
    return (text if as_json else ev.to_text()), figures


#: the file a complete report folder holds, written last (pipeline.report.write)
REPORT_MARKER = ".armtrack-report"

STAGES = {
    "fuse": Stage("fuse", ".mcap", "armtrack.pipeline.batch.stages:run_fuse", mcap=True, inputs=("cal_file", "arm_file")),
    "report": Stage("report", "", "armtrack.pipeline.report.write:run_report", marker=REPORT_MARKER,
                    page="armtrack.pipeline.report.study:write_study_page"),
    "kinematics": Stage("kinematics", ".mcap", "armtrack.pipeline.batch.stages:run_kinematics", mcap=True,
                        inputs=("arm_file",), local_options={"arm_out": "--arm-out", "csv": "--csv", "sto": "--sto",
                                                       "trc": "--trc"}),
    "calibrate apply": Stage("calibrate apply", ".mcap", "armtrack.pipeline.batch.stages:run_apply", mcap=True,
                             inputs=("cal_file",)),
    "evaluate": Stage("evaluate", ".json", "armtrack.pipeline.batch.stages:run_evaluate"),
}


def stage(name: str) -> Stage:
    try:
        return STAGES[name]
    except KeyError:
        raise ArmtrackError(f"no stage {name!r}; stages: {', '.join(STAGES)}") from None


def stem(path: str) -> str:
    """An input's name without its folder and extension (a bag folder's own name)."""
    return os.path.splitext(os.path.basename(os.path.normpath(path.rstrip("/"))))[0]
