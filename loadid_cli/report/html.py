"""The report as one self-contained HTML page (figures embedded), readable offline and printable.

Every number on the page is read from the results dictionary that is also written as
``results.json``; nothing is computed here but the formatting.
"""

from __future__ import annotations

import base64
import html
import math
import struct
from collections.abc import Sequence
from typing import Any

from .._fmt import format_value

__all__ = ["render_html", "format_value"]

_CSS = """
:root { --fg: #1b1b1b; --mute: #5a5a5a; --line: #d0d0d0; --bg-alt: #f5f6f8; }
body { font: 15px/1.45 -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, sans-serif;
       color: var(--fg); max-width: 60rem; margin: 2rem auto; padding: 0 1.2rem; }
h1 { font-size: 1.6rem; margin-bottom: .2rem; }
h2 { font-size: 1.25rem; border-bottom: 1px solid var(--line); padding-bottom: .2rem;
     margin-top: 2.2rem; }
h3 { font-size: 1.05rem; margin-top: 1.4rem; }
p.meta, .mute { color: var(--mute); }
table { border-collapse: collapse; margin: .6rem 0 1rem; font-size: .88rem; max-width: 100%; }
caption { caption-side: top; text-align: left; font-size: .82rem; color: var(--mute);
          padding-bottom: .2rem; }
.table-wrap { overflow-x: auto; }
th, td { border-bottom: 1px solid var(--line); padding: .22rem .6rem; text-align: left;
         vertical-align: top; }
th { background: var(--bg-alt); font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.num.pm { white-space: normal; }
td.num.pm span { white-space: nowrap; }
tr.bad td { color: #a40000; }
figure { margin: 1.2rem 0; break-inside: avoid; page-break-inside: avoid; }
figure img { width: 100%; max-width: 780px; height: auto; display: block; }
figcaption { font-size: .85rem; color: var(--mute); margin-top: .3rem; max-width: 780px; }
pre { background: var(--bg-alt); padding: .6rem .8rem; overflow-x: auto; font-size: .8rem; }
code { font-size: .9em; }
ul.warn li { color: #8a4b00; }
nav ol { columns: 2; font-size: .9rem; }
@media print {
  body { max-width: none; margin: 0; padding: 0; font-size: 10pt; }
  nav { display: none; }
  h2, h3 { break-after: avoid; page-break-after: avoid; }
  table, pre, figure, figure img, figcaption { break-inside: avoid; page-break-inside: avoid; }
  thead { display: table-header-group; }
  /* two figures to an A4 page: each at most 118 mm high, its aspect kept */
  figure img { width: auto; height: auto; max-width: 100%; max-height: 118mm; }
  figcaption { max-width: none; }
  .table-wrap { overflow: visible; }
  a { color: inherit; text-decoration: none; }
}
"""


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _g(x: Any, fmt: str = ".4g") -> str:
    if x is None:
        return "—"
    if isinstance(x, float) and not math.isfinite(x):
        return "∞" if x > 0 else "—"
    if isinstance(x, int | float):
        return format(x, fmt)
    return _e(x)


def _scaled(x: Any, factor: float, unit: str) -> str:
    """``x·factor`` with its unit, or "unobservable" for a missing value."""
    if x is None or not math.isfinite(x):
        return "unobservable"
    return f"{x * factor:.3g}{unit}"


def _cell(c: Any) -> str:
    """A numeric cell; a ``value ± std`` may break before its ``±`` on a narrow page (each
    half stays whole), so that a table of several estimates fits an 800 px window."""
    text = str(c)
    if " ± " in text:
        value, std = text.split(" ± ", 1)
        return f'<td class="num pm"><span>{value}</span> <span>± {std}</span></td>'
    return f'<td class="num">{text}</td>'


def _table(caption: str, head: Sequence[str] | None, rows: Sequence[Sequence[Any]],
           num_from: int = 1, classes: Sequence[str] | None = None) -> str:
    """A table with its caption (HTML already escaped in ``rows``)."""
    thead = "" if head is None else (
        "<thead><tr>" + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr></thead>")
    out = [f'<div class="table-wrap"><table><caption>{_e(caption)}</caption>{thead}<tbody>']
    for k, row in enumerate(rows):
        cls = f' class="{classes[k]}"' if classes and classes[k] else ""
        cells = "".join(_cell(c) if j >= num_from else f"<td>{c}</td>"
                        for j, c in enumerate(row))
        out.append(f"<tr{cls}>{cells}</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


#: A component this far below a vector's largest one is round-off, printed as 0.
_ROUND_OFF = 1e-9


def _vec(v: Any, fmt: str = ".4g") -> str:
    if v is None:
        return "—"
    big = max((abs(x) for x in v if isinstance(x, int | float) and math.isfinite(x)),
              default=0.0)
    return "(" + ", ".join(
        _g(0.0 if isinstance(x, float) and abs(x) < _ROUND_OFF * big else x, fmt)
        for x in v) + ")"


class _Figures:
    """Numbers the figures in order and renders them with their PNG embedded."""

    def __init__(self, figures) -> None:
        self.by_section: dict[str, list] = {}
        for f in figures:
            self.by_section.setdefault(f.section, []).append(f)
        self.n = 0

    def render(self, section: str) -> str:
        out = []
        for f in self.by_section.get(section, []):
            self.n += 1
            png = f.files[f"{f.stem}.png"]
            data = base64.b64encode(png).decode("ascii")
            links = " · ".join(f'<a href="figures/{_e(name)}">{_e(name.rsplit(".", 1)[1].upper())}'
                               "</a>" for name in f.files)
            width, height = struct.unpack(">II", png[16:24])  # the PNG's IHDR chunk
            thesis = getattr(f, "thesis", "")
            ref = ""
            if thesis:
                plural = "s" if any(c in thesis for c in ",–") else ""
                ref = f" (thesis figure{plural} {_e(thesis)})"
            out.append(
                f'<figure id="fig-{_e(f.stem)}" data-file="figures/{_e(f.stem)}.png">'
                f'<img src="data:image/png;base64,{data}" width="{width}" height="{height}" '
                f'alt="{_e(getattr(f, "alt", "") or f.title)}">'
                f"<figcaption><b>Figure {self.n}{ref}: {_e(f.title)}.</b> {_e(f.caption)} "
                f'<span class="mute">({links})</span></figcaption></figure>')
        return "".join(out)


#: Stream metadata shown in the data section (all of it is in results.json).
_STREAM_COLUMNS = {"name": "stream", "topic": "topic", "type": "type", "count": "messages",
                   "rate_hz": "rate (Hz)", "rate": "rate (Hz)", "jitter_s": "jitter (s)",
                   "n_gaps": "gaps"}


def _data(rep: dict, figs: _Figures) -> str:
    d = rep["data"]
    rows = [
        ("file", _e(d["file"])),
        ("size", f"{d['file_bytes'] / 1e6:.2f} MB" if d.get("file_bytes") else "—"),
        ("samples", f"{d['n_samples']} ({d['used_samples']} used, "
                    f"{_g(d['used_span'][0])} to {_g(d['used_span'][1])} s)"),
        ("time span", f"{_g(d['t_start'])} to {_g(d['t_end'])} s "
                      f"({_g(d['duration'])} s)"),
        ("sample rate", f"{_g(d['rate_hz'])} Hz (median), largest gap {_g(d['max_gap_s'])} s"),
        ("sensors (arms)", ", ".join(_e(s) for s in d["sensors"])
         + f"; reference {{1}} = {_e(d['reference'])}"),
        ("accelerations", _e(d["accelerations"])),
        ("gravity (world)", _vec(d["gravity"]) + " m/s²"),
    ]
    if d.get("extras"):
        ex = d["extras"]
        shown = ", ".join(_e(x) for x in ex[:12]) + (" …" if len(ex) > 12 else "")
        rows.append(("other columns", f"{len(ex)}: {shown}"))
    out = [_table("The log and the samples used", None, rows, num_from=99)]
    if d.get("streams"):
        present = {k for s in d["streams"] for k in s}
        keys = [k for k in _STREAM_COLUMNS if k in present]
        out.append("<h3>Streams</h3>")
        out.append(_table("Streams of the log", [_STREAM_COLUMNS[k] for k in keys],
                          [[_g(s.get(k)) for k in keys] for s in d["streams"]], num_from=99))
    if d.get("grasp"):
        out.append("<h3>Grasp geometry</h3><p>Relative poses of the sensors in the reference "
                   "frame {1}, the mean over the log, and how far they moved (a rigid grasp "
                   "does not move).</p>")
        out.append(_table(
            "Mean relative pose of each sensor in {1}",
            ["sensor", "position r₁ᵢ (m)", "rotation R₁ᵢ, rotation vector (deg)",
             "largest move (mm)", "largest turn (deg)"],
            [[_e(g["sensor"]), _vec(g["position"]), _vec(g["rotation_rotvec_deg"], ".3f"),
              _g(g["max_position_deviation"] * 1e3, ".3g"),
              _g(g["max_angle_deviation_deg"], ".3g")] for g in d["grasp"]]))
    if d.get("warnings"):
        out.append("<h3>Warnings</h3><ul class=\"warn\">"
                   + "".join(f"<li>{_e(w)}</li>" for w in d["warnings"]) + "</ul>")
    out.append(figs.render("data"))
    return "".join(out)


def _observability(rep: dict, figs: _Figures) -> str:
    o = rep["observability"]
    out = ["",
           "<p>Singular values of the stacked regressor over the samples used (2.20–2.22) and "
           "the observability index O = (σ₁⋯σ_L)^(1/L)/√M (2.23). <i>Raw</i>: SI units, as "
           "the report computes them; <i>normalized</i>: columns equilibrated, unit-free. "
           "O is 0 when the rank is deficient.</p>"]
    rows = [[_e("samples used"), _g(o["sigma_min"]), _g(o["sigma_max"]),
             _g(o["condition_number"]), _g(o["O"]), f"{o['rank']}/{o['n_parameters']}",
             _g(o["normalized"]["condition_number"]), _g(o["normalized"]["O"])]]
    for name, so in (o.get("sequences") or {}).items():
        rows.append([_e(name), _g(so["sigma_min"]), _g(so["sigma_max"]),
                     _g(so["condition_number"]), _g(so["O"]),
                     f"{so['rank']}/{so['n_parameters']}", "", ""])
    out.append(_table("Singular values and observability index", [
        "", "σ_min", "σ_max", "condition number", "O", "rank",
                       "condition (normalized)", "O (normalized)"], rows))
    unobs = [("samples used", o)] + list((o.get("sequences") or {}).items())
    items = []
    for name, so in unobs:
        if so["unobservable"]:
            combos = "; ".join(c["expression"] for c in so.get("unobservable_combinations", []))
            items.append(f"<li><b>{_e(name)}</b>: " + ", ".join(
                f"<code>{_e(u)}</code>" for u in so["unobservable"])
                + (f" (unobservable directions: {_e(combos)})" if combos else "") + "</li>")
    if items:
        out.append("<p>Unobservable parameters, judged against the measured noise (a "
                   "direction whose standard error exceeds the parameter's physical scale):"
                   "</p><ul>" + "".join(items) + "</ul>")
    else:
        out.append("<p>Every parameter is observable on every run.</p>")
    s = o.get("series")
    if s:
        un = s["unexciting"]
        txt = ", ".join(f"{a:.4g}–{b:.4g} s" for a, b in un) if un else "none"
        out.append(f"<p>Persistent excitation (2.17) over {s['window']:g} s windows, every "
                   f"{s['step']:g} s: stretches not exciting ({_e(s['criterion'])}): {txt}.</p>")
    out.append(figs.render("observability"))
    return "".join(out)


def _estimates(results: dict, rep: dict) -> str:
    est = rep["estimates"]
    seqs = est["sequences"]
    truth = (rep.get("truth") or {}).get("values")
    head = ["quantity", "unit", "batch, samples used"] + [f"batch, {n}" for n in seqs]
    if truth:
        head += ["true", "error (samples used)"]
    rows = []
    seq_rows = {n: {r["key"]: r for r in rr} for n, rr in seqs.items()}
    for r in est["rows"]:
        row = [_e(r["label"]), _e(r["unit"]), format_value(r["value"], r["std"])]
        for n in seqs:
            sr = seq_rows[n].get(r["key"])
            row.append(format_value(sr["value"], sr["std"]) if sr else "—")
        if truth:
            tv = truth.get(r["key"])
            row.append(_g(None if tv is None else round(tv, 12) + 0.0, ".6g"))
            row.append(_g(r["value"] - tv, ".3g") if tv is not None and r["value"] is not None
                       and math.isfinite(r["value"]) else "—")
        rows.append(row)
    out = ["",
           f"<p>Batch weighted least squares, model <code>{_e(results['model'])}</code>, "
           f"reference <code>{_e(results['reference'])}</code>, {results['n_samples']} "
           "samples: the numbers of <code>loadid estimate --json</code> on the same input. "
           "Value ± standard error; the centre of mass is in the reference frame, the inertia "
           "about the centre of mass in the reference axes.</p>",
           _table("Batch estimates" + (" and true values" if truth else ""), head, rows,
                  num_from=2)]
    errs = rep.get("errors")
    if errs:
        erow = []
        for name, e in errs.items():
            label = "samples used" if name == "estimate" else name
            erow.append([
                _e(label),
                _scaled(e.get("mass_relative"), 100, " %"),
                _scaled(e.get("com_norm"), 1e3, " mm"),
                _scaled(e.get("inertia_com_relative_to_largest_moment"), 100, " %"),
            ])
        out.append("<h3>Errors against the truth</h3>")
        out.append(_table("Errors against the truth", [
            "run", "mass (relative)", "centre of mass (distance)",
                           "inertia about c (largest element / largest true moment)"], erow))
    cons = results["physical_consistency"]
    state = {True: "yes", False: "<b>no</b>", None: "unknown (unobservable parameters)"}
    checks = ", ".join(f"{_e(k.replace('_', ' '))}: {state[v]}"
                       for k, v in cons["checks"].items())
    out.append(f"<h3>Physical consistency</h3><p>Physically consistent: {state[cons['ok']]} "
               f"({checks}).")
    if results.get("principal_moments") is not None:
        out.append(" Principal moments about the centre of mass: "
                   + _vec(results["principal_moments"]) + " kg·m².")
    out.append("</p>")
    for n, d in results.get("sequences", {}).items():
        c = d["physical_consistency"]
        out.append(f"<p class=\"mute\">Sequence {_e(n)}: physically consistent: "
                   f"{state[c['ok']]}.</p>")
    combos = results.get("identifiable_combinations",
                         results.get("unobservable_combinations")) or []
    if combos:
        out.append("<p>Determinable combinations of the unobservable parameters:</p><ul>"
                   + "".join(f"<li><code>{_e(c['expression'])}</code> = "
                             f"{format_value(c['value'], c['std'])}</li>"
                             for c in combos) + "</ul>")
    rms = results["residual_rms"]
    out.append("<p>Residual RMS per measured channel: "
               + ", ".join(f"{_e(k)} {_g(v, '.3g')}" for k, v in rms.items())
               + " (N, N·m).</p>")
    if results["warnings"]:
        out.append("<ul class=\"warn\">" + "".join(f"<li>{_e(w)}</li>"
                                                  for w in results["warnings"]) + "</ul>")
    return "".join(out)


def _rls(rep: dict) -> str:
    r = rep["rls"]
    out = ["<h3>Batch against recursive least squares</h3>",
           f"<p>{_e(r['description'])}"]
    tol = r.get("convergence_tolerances")
    if tol:
        against = {"truth": "the true value", "final": "the final estimate"}[
            r["convergence_reference"]]
        out.append(f" Convergence time: the first time after which the RLS estimate stays "
                   f"within {100 * tol['mass']:g} % (mass), {1e3 * tol['com']:g} mm (centre "
                   f"of mass), {100 * tol['inertia']:g} % of the largest moment (inertia) and "
                   f"{tol['offset']:g} N or N·m (offsets) of {against}; — when it never "
                   "settles or the quantity is unobservable.")
    out.append("</p>")
    for name, run in r["runs"].items():
        rows = []
        for row in run["rows"]:
            rows.append([_e(row["label"]), _e(row["unit"]),
                         format_value(row["batch"], row["batch_std"]),
                         format_value(row["rls"], row["rls_std"]),
                         _g(row.get("convergence_time"), ".3g")])
        out.append(f"<p><b>{_e(name)}</b> ({_g(run['t_span'][0])} to "
                   f"{_g(run['t_span'][1])} s)" + (
                       f", covariance resets at {', '.join(_g(x) for x in run['resets'])} s"
                       if run.get("resets") else "") + "</p>")
        out.append(_table(f"Batch against RLS: {name}",
                          ["quantity", "unit", "batch", "RLS (end)", "convergence time (s)"],
                          rows, num_from=2))
    return "".join(out)


def _tracking(rep: dict, figs: _Figures) -> str:
    tr = rep["tracking"]
    rows = [[_e(n), _e(r["source"].replace("\\", "/").rsplit("/", 1)[-1])]
            + [_g(r["rms_error"][a], ".3g") for a in "xyz"]
            + [_g(r["rms_error_norm"], ".3g")] for n, r in tr["runs"].items()]
    return ("<p>Desired against actual angular velocity of "
            "the object, and the RMS of their difference over the samples used (rad/s).</p>"
            + _table("RMS tracking error (rad/s)", ["run", "log", "ω_x", "ω_y", "ω_z", "norm"],
                     rows, num_from=2)
            + figs.render("tracking"))


def _validation(rep: dict, figs: _Figures) -> str:
    v = rep["validation"]
    a, b = v["t_span"]
    fit = v["fit"]
    rows = {r["key"]: r for r in fit["rows"]}
    mass = rows.get("mass")
    blocks = ", ".join(f"{_g(x)}–{_g(y)} s" for x, y in v["held_out"])
    out = [f"<p>The estimate is checked on motion that it was not fitted on, as "
           f"<code>loadid estimate --holdout {v['fraction']:g}</code> does with the same "
           "options: the span is cut into "
           f"{v['blocks']} equal parts and the last {100 * v['fraction']:g} % of each is held "
           f"out ({blocks}; {v['n_samples']} samples, {_g(a)} to {_g(b)} s). A second batch "
           f"fit on the other {fit['n_samples']} samples"
           + (f" (mass {format_value(mass['value'], mass['std'])} kg)" if mass else "")
           + " predicts the wrench on them, with the "
           f"<code>{_e(v['model'])}</code> model and the same regressor as the fit"
           + (" (" + ", ".join(f"<code>{_e(u)}</code>" for u in fit["unobservable"])
              + ", unobservable, set from the identifiable combinations)"
              if fit["unobservable"] else "")
           + "; the estimates of the other sections use every sample. The ratio is the "
           "residual RMS over the noise level of the measurement (from its third "
           "differences, as the estimator weights): "
           "near 1 when only noise is left. Variance explained is 1 − Σr²/Σ(y − ȳ)²; motion "
           "R² is the share of the residual variance that the kinematic signals explain (a "
           "wrong parameter leaves a residual that follows the motion).</p>"]
    trows, classes = [], []
    for name, rms in v["residual_rms"].items():
        unit = "N·m" if name.rsplit(".", 1)[-1].startswith("t") else "N"
        ratio = v["ratio"][name]
        trows.append([f"<code>{_e(name)}</code>", unit, _g(rms), _g(v["noise_std"][name]),
                      _g(ratio, ".2f"), _g(v["variance_explained"][name], ".5f"),
                      _g(v["motion_r2"][name], ".3f")])
        flagged = any(f.startswith(f"{name}:") for f in v["flags"])
        classes.append("bad" if flagged else "")
    out.append(_table("Held-out residual per axis", [
        "axis", "unit", "residual RMS", "noise std", "ratio", "variance explained",
        "motion R²"], trows, num_from=2, classes=classes))
    if v["flags"]:
        out.append("<p><b>Misfit on the held-out samples:</b></p><ul class=\"warn\">"
                   + "".join(f"<li>{_e(f)}</li>" for f in v["flags"]) + "</ul>")
    else:
        out.append(f"<p>No misfit: every ratio is at most {v['ratio_limit']:g} and no "
                   f"residual follows the motion (motion R² limit {v['motion_r2_limit']:.3g})."
                   "</p>")
    if v.get("warnings"):
        out.append("<ul class=\"warn\">" + "".join(f"<li>{_e(w)}</li>" for w in v["warnings"])
                   + "</ul>")
    out.append(figs.render("validation"))
    return "".join(out)


def _study(rep: dict) -> str:
    st = rep["study"]
    cells = st["cells"]
    cases = []
    for c in cells:
        if c["case"] not in [x[0] for x in cases]:
            cases.append((c["case"], c["excited"]))
    groups = []
    for c in cells:
        key = (c["axes"], c["scaling"], c["motion"])
        if key not in groups:
            groups.append(key)
    out = ["",
           f"<p>{_e(st['description'])}. O of the model with and without offsets for "
           "the four excitation cases of the report's table (§2.3.1), from "
           "<code>loadid study excitation</code>.</p>"]
    for axes, scaling, motion in groups:
        head = ["direction"] + [c for c, _ in cases]
        rows = [[f"ω_{a}"] + ["sinus" if exc[k] else "null" for _, exc in cases]
                for k, a in enumerate("xyz")]
        for off, label in ((True, "O, model with offsets"), (False, "O, model without offsets")):
            vals = []
            for case, _ in cases:
                c = next(x for x in cells if (x["axes"], x["scaling"], x["motion"], x["case"],
                                              x["offsets"]) == (axes, scaling, motion, case, off))
                flag = "" if c["rank"] == c["n_parameters"] else \
                    f" (rank {c['rank']}/{c['n_parameters']})"
                vals.append(_g(c["O"]) + flag)
            rows.append([label] + vals)
            if scaling == "raw" and motion == "angular":
                key = "with_offsets" if off else "without_offsets"
                rows.append([label.replace("O,", "report:")]
                            + [_g(v) for v in st["report"][key]])
        out.append(f"<h3>ω prescribed in {_e(axes)} axes, {_e(scaling)} scaling</h3>")
        out.append(_table(f"O of the excitation cases, ω in {axes} axes, {scaling} scaling",
                          head, rows, num_from=99))
        unobs = [f"<li>{_e(c['case'])}, {'with' if c['offsets'] else 'without'} offsets: "
                 + ", ".join(f"<code>{_e(u)}</code>" for u in c["unobservable"]) + "</li>"
                 for c in cells if c["unobservable"] and (c["axes"], c["scaling"],
                                                          c["motion"]) == (axes, scaling, motion)]
        if unobs:
            out.append("<p>Unobservable parameters:</p><ul>" + "".join(unobs) + "</ul>")
    return "".join(out)


def _css_string(text: str) -> str:
    """``text`` as a CSS string literal that is also safe inside ``<style>``."""
    out = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ")
    return '"' + out.replace("<", "\\3c ").replace(">", "\\3e ") + '"'


def _page_css(rep: dict) -> str:
    """Print layout: A4 pages with the log's name and hash in the header, page numbers below."""
    d = rep["data"]
    name = d["file"].replace("\\", "/").rsplit("/", 1)[-1]
    head = name + (f" · SHA-256 {d['sha256'][:16]}…" if d.get("sha256") else "")
    small = "font-size: 8pt; color: #555; font-family: sans-serif;"
    return ("@page { size: A4; margin: 17mm 14mm 15mm 14mm; "
            f"@top-left {{ content: {_css_string(head)}; {small} }} "
            f"@top-right {{ content: {_css_string(rep['title'])}; {small} }} "
            f'@bottom-right {{ content: "page " counter(page) " of " counter(pages); {small} }} }}')


def render_html(results: dict[str, Any], figures) -> str:
    """The report page.

    Parameters
    ----------
    results : dict
        The JSON-ready results of :func:`loadid_cli.report.build.build_report`.
    figures : sequence of FigureRecord
        Embedded as PNG; each links to its PNG and SVG files in ``figures/``.
    """
    rep = results["report"]
    figs = _Figures(figures)
    parts = [f"<h1>{_e(rep['title'])}</h1>",
             f"<p class=\"meta\">Made by loadid {_e(rep['loadid_version'])} from "
             f"<code>{_e(rep['data']['file'])}</code>"
             + (f" (SHA-256 <code>{_e(rep['data']['sha256'])}</code>)"
                if rep["data"].get("sha256") else "")
             + ". Figures as PNG and SVG in "
             "<code>figures/</code>, every number in <code>results.json</code>"
             + (", the payload in <code>payload.urdf.xml</code>"
                if (rep.get("urdf") or {}).get("file") else "") + ".</p>"]
    sections = [("data", "Data", _data(rep, figs))]
    if "observability" in rep:
        sections.append(("observability", "Observability", _observability(rep, figs)))
    est = _estimates(results, rep)
    if "rls" in rep:
        est += _rls(rep)
    urdf = rep.get("urdf") or {}
    if urdf.get("file"):
        est += (f"<p>The payload as a URDF <code>&lt;inertial&gt;</code> element (origin at "
                f"the centre of mass, inertia about it, axes of "
                f"<code>{_e(urdf['frame'])}</code>): "
                '<a href="payload.urdf.xml">payload.urdf.xml</a>.</p>')
    else:
        est += f"<p>No URDF file: {_e(urdf.get('reason', ''))}.</p>"
    sections.append(("estimates", "Estimates", est))
    if figs.by_section.get("convergence"):
        sections.append(("convergence", "Convergence", (
            "<p>The RLS estimates as the log is replayed sample by sample, as they would "
            "evolve online inside the controller (cf. figures 2.4–2.5 and 2.8–2.12 of the "
            "report).</p>" + figs.render("convergence"))))
    if "tracking" in rep:
        sections.append(("tracking", "Tracking", _tracking(rep, figs)))
    if "validation" in rep:
        sections.append(("validation", "Validation", _validation(rep, figs)))
    if "study" in rep:
        sections.append(("study", "Excitation study", _study(rep)))
    if rep.get("omitted"):
        sections.append(("omitted", "Not in this report", "<ul>" + "".join(
            f"<li><b>{_e(k)}</b>: {_e(v)}.</li>" for k, v in rep["omitted"].items())
            + "</ul>"))
    toc = [(a, t) for a, t, _ in sections]
    body = [f'<h2 id="{a}">{k}. {_e(t)}</h2>{b}' for k, (a, t, b) in
            enumerate(sections, start=1)]
    nav = "<nav><ol>" + "".join(f'<li><a href="#{a}">{_e(t)}</a></li>' for a, t in toc) \
        + "</ol></nav>"
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{_e(rep['title'])}</title><style>{_CSS}{_page_css(rep)}</style></head><body>"
            + "".join(parts) + nav + "".join(body) + "</body></html>\n")
