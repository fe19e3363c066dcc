"""The report's one self-contained HTML page: the summary tables, every figure inline, provenance."""

from __future__ import annotations

import base64
import html

from armtrack.pipeline.report.data import ReportData


def summary_rows(summary: dict) -> list[tuple[str, str, float]]:
    """The summary as (scope, quantity, value) rows, for the CSV and the HTML table."""
    rows = []
    for seg, row in summary["segments"].items():
        rows += [(seg, k, v) for k, v in row.items()]
    for topic, row in summary.get("positions", {}).items():
        rows += [(topic, k, v) for k, v in row.items()]
    for joint, row in summary.get("joints", {}).items():
        rows += [(joint, k, v) for k, v in row.items()]
    return rows


#: the style of armtrack's pages (a recording's report, a study's)
PAGE_STYLE = ("<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}"
              "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;font-size:90%}"
              "th{background:#eee}img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}code{background:#f4f4f4}"
              ".failed{color:#a00}</style>")


def _fmt(v) -> str:
    return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else html.escape(str(v)))


def report_page(data: ReportData, figures: dict[str, bytes]) -> str:
    s = data.summary
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>armtrack report</title>",
        PAGE_STYLE,
        "</head><body>",
        f"<h1>armtrack report</h1><p>Source: <code>{html.escape(str(data.source))}</code></p>",
        "<h2>Summary</h2>",
        "<table><tr><th>segment</th><th>epsilon raw peak / RMS (g)</th><th>epsilon compensated peak / RMS (g)</th>"
        "<th>accelerometer attitude error, raw peak / RMS (deg)</th><th>compensated (deg)</th>"
        "<th>fused orientation error, compensated RMSE / peak (deg)</th><th>uncompensated (deg)</th></tr>",
    ]
    for seg, r in s["segments"].items():
        def pair(a, b):
            return f"{_fmt(r.get(a))} / {_fmt(r.get(b))}"
        comp_key = "compensated" if "orientation_compensated_rmse_deg" in r else "fused"
        parts.append(
            f"<tr><td>{seg}</td><td>{pair('epsilon_raw_peak_g', 'epsilon_raw_rms_g')}</td>"
            f"<td>{pair('epsilon_compensated_peak_g', 'epsilon_compensated_rms_g')}</td>"
            f"<td>{pair('observation_error_raw_peak_deg', 'observation_error_raw_rms_deg')}</td>"
            f"<td>{pair('observation_error_compensated_peak_deg', 'observation_error_compensated_rms_deg')}</td>"
            f"<td>{pair(f'orientation_{comp_key}_rmse_deg', f'orientation_{comp_key}_peak_deg')}</td>"
            f"<td>{pair('orientation_uncompensated_rmse_deg', 'orientation_uncompensated_peak_deg')}</td></tr>")
    parts.append("</table>")
    parts.append("<p>The paper (Zhang et al. 2010, Figs. 6-7): epsilon peaks of about 0.7 g brought within 0.1 g by the "
                 "compensation; the attitude the raw accelerometer implies errs by peaks of about 20 deg (upper arm) "
                 "and 50 deg (forearm).</p>")
    if s.get("positions") or s.get("joints"):
        parts.append("<table><tr><th>quantity</th><th>RMSE</th><th>peak</th></tr>")
        for topic, r in s.get("positions", {}).items():
            parts.append(f"<tr><td>{topic} (cm)</td><td>{_fmt(r['rmse_cm'])}</td><td>{_fmt(r['peak_cm'])}</td></tr>")
        for joint, r in s.get("joints", {}).items():
            parts.append(f"<tr><td>{joint} (deg)</td><td>{_fmt(r['rmse_deg'])}</td><td>{_fmt(r['peak_deg'])}</td></tr>")
        parts.append("</table>")
    if s.get("alignment"):
        parts.append("<h2>Reference alignment</h2><p>The motion-capture reference was put on the IMU's clock and in "
                     "each estimate's frames first: the time offset and the marker body's rotation from the angular "
                     "rates, the world rotation from each estimate's mean (its constant error is removed with it).</p>"
                     "<table><tr><th>estimate</th><th>reference</th><th>time offset (ms)</th>"
                     "<th>sensor from marker (deg)</th><th>mocap world from estimate's (deg)</th>"
                     "<th>spread (deg rms)</th><th>RMSE against it (deg)</th><th>problems</th></tr>")
        rmse = {t: e.total_rmse_deg for t, e in (data.evaluation.rows if data.evaluation else [])}
        for topic, a in s["alignment"].items():
            flags = "" if a["offset_determined"] and a["body_determined"] and a["world_determined"] else " (NOT DETERMINED)"
            parts.append(f"<tr><td>{html.escape(topic)}</td><td><code>{html.escape(a['reference'])}</code></td>"
                         f"<td>{a['offset_ms']:+.2f}</td><td>{a['sensor_from_marker_deg']:.2f}</td>"
                         f"<td>{a['mocap_from_world_deg']:.2f}</td><td>{_fmt(a['world_spread_deg'])}</td>"
                         f"<td>{_fmt(rmse.get(topic))}</td>"
                         f"<td>{html.escape('; '.join(a['problems'])) + flags or '-'}</td></tr>")
        parts.append("</table>")
    if data.calibration is not None:
        parts.append("<h2>Calibration</h2><table><tr><th>segment</th><th>sensor</th><th>quality</th></tr>")
        for seg, block in data.calibration["segments"].items():
            for sensor, b in block.items():
                q = b.get("quality", {}) if isinstance(b, dict) else {}
                keys = ("rms_residual_mg", "max_residual_mg", "distinct_poses", "static_samples", "norm_spread_percent",
                        "norm_spread_beyond_noise_percent", "coverage", "dip_std_deg")
                text = ", ".join(f"{k} {_fmt(q[k])}" for k in keys if k in q)
                parts.append(f"<tr><td>{seg}</td><td>{sensor}</td><td>{text}</td></tr>")
        parts.append("</table>")
    parts.append("<h2>Figures</h2>")
    for name, png in figures.items():
        b64 = base64.b64encode(png).decode()
        parts.append(f"<h3>{html.escape(name)}</h3><img alt='{html.escape(name)}' src='data:image/png;base64,{b64}'>")
    parts.append("<h2>Provenance</h2><table><tr><th>stage</th><th>armtrack</th><th>created</th><th>arguments</th>"
                 "<th>inputs (SHA-256)</th></tr>")
    for p in data.provenance:
        parts.append(f"<tr><td>{_fmt(p.get('stage'))}</td><td>{_fmt(p.get('armtrack_version'))}</td>"
                     f"<td>{_fmt(p.get('created_utc', '-'))}</td><td><code>{_fmt(p.get('arguments'))}</code></td>"
                     f"<td><code>{_fmt(p.get('inputs'))}</code></td></tr>")
    parts.append("</table></body></html>")
    return "\n".join(parts)
