"""A study's page: one row per recording of a ``report`` batch, each linking its own report."""

from __future__ import annotations

import html
import os

from armtrack.formats import remote
from armtrack.pipeline.batch.run import SUMMARY_CSV, Outcome, write_text
from armtrack.pipeline.report.page import PAGE_STYLE, _fmt

#: the study page, in the batch's output folder
STUDY_PAGE = "index.html"
#: per segment, the columns the study table shows: (summary key, heading)
COLUMNS = (("orientation_compensated_rmse_deg", "RMSE (deg)"),
           ("orientation_compensated_peak_deg", "peak (deg)"),
           ("orientation_uncompensated_rmse_deg", "RMSE uncomp. (deg)"),
           ("epsilon_raw_peak_g", "&epsilon; raw peak (g)"),
           ("epsilon_compensated_peak_g", "&epsilon; comp. peak (g)"))


def study_page(outcomes: list[Outcome]) -> str:
    segments = sorted({name.split(".", 1)[0] for o in outcomes for name in o.figures
                       if name.endswith(tuple(key for key, _ in COLUMNS))})
    shown = [(seg, key, head) for seg in segments for key, head in COLUMNS
             if any(f"{seg}.{key}" in o.figures for o in outcomes)]
    failed = sum(o.status == "failed" for o in outcomes)
    parts = ["<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>armtrack study</title>", PAGE_STYLE,
             "</head><body><h1>armtrack study</h1>",
             f"<p>{len(outcomes)} recordings, {failed} failed. Each row links the recording's own report; "
             f"the figures are its summary's (against the recording's truth where it has one). "
             f"The same table as CSV: <a href='{SUMMARY_CSV}'>{SUMMARY_CSV}</a>.</p>",
             "<p>Orientation error against truth: RMSE and peak of the compensated (main) estimate, RMSE of the "
             "uncompensated one; &epsilon; = |a| - g, raw and after compensation.</p>",
             "<table><tr><th rowspan='2'>recording</th><th rowspan='2'>status</th><th rowspan='2'>seconds</th>"
             + "".join(f"<th colspan='{sum(s == seg for s, _, _ in shown)}'>{html.escape(seg)}</th>" for seg in segments
                       if any(s == seg for s, _, _ in shown)) + "</tr><tr>"
             + "".join(f"<th>{head}</th>" for _, _, head in shown) + "</tr>"]
    for o in outcomes:
        name = html.escape(os.path.basename(o.source.rstrip("/")))
        link = os.path.basename(str(o.target).rstrip("/"))
        cell = (f"<a href='{html.escape(link)}/index.html'>{name}</a>" if o.status != "failed" else name)
        if o.status == "failed":  # its error across the figures' columns
            parts.append(f"<tr><td>{cell}</td><td class='failed'>failed</td><td>{o.seconds:.1f}</td>"
                         f"<td class='failed' colspan='{max(1, len(shown))}'>{html.escape(o.message)}</td></tr>")
            continue
        parts.append(f"<tr><td>{cell}</td><td>{o.status}</td><td>{o.seconds:.1f}</td>"
                     + "".join(f"<td>{_fmt(o.figures.get(f'{seg}.{key}'))}</td>" for seg, key, _ in shown) + "</tr>")
    parts.append("</table></body></html>")
    return "\n".join(parts)


def write_study_page(folder: str, outcomes: list[Outcome]) -> str:
    """The study page in ``folder`` (written whole); returns its path."""
    path = remote.join(folder, STUDY_PAGE)
    write_text(path, study_page(outcomes))
    return path
