"""The report: ``report.md`` (Markdown) and ``report.html`` built from it with Python-Markdown.

The HTML page is the Markdown converted with Python-Markdown's ``tables`` (real ``<th>``
header rows, right-aligned numbers), ``footnotes`` and ``attr_list`` extensions plus
:class:`FigureExtension`, which turns an image paragraph followed by an italic paragraph
starting with "Figure" into ``<figure>`` with a ``<figcaption>``, put into the
:data:`PAGE` template (``string.Template``). Units are written as they are printed
(kg·m², N·m, rad/s²); the run timings go to ``timings.csv`` and a footnote.
"""
from __future__ import annotations

import math
import string
from pathlib import Path
from xml.etree import ElementTree as etree

import numpy as np

PAPER_TABLE1 = {  # the paper's Table 1 (percent)
    ("IAFC", "without"): (0.35, 0.38, 0.32, 0.35), ("IAFC", "with"): (0.49, 0.53, 0.65, 0.56),
    ("AFC", "without"): (0.35, 0.38, 0.32, 0.35), ("AFC", "with"): (0.86, 0.96, 1.27, 1.03),
    ("F&L", "without"): (0.20, 0.21, 0.35, 0.25), ("F&L", "with"): (13.83, 13.59, 8.76, 12.06),
}


def example_run(runs: list[Path]) -> Path:
    """The run CSV to name as an example: IAFC with disturbance."""
    return next((p for p in runs if p.name == "iafc_circle_with.csv"), runs[-1])


CAPTIONS = {
    "fig5_trajectory": (
        "Figure 5. Circular trajectory tracking (the paper's Fig. 5), (a) without and (b) with the "
        "disturbance. The reference (black dashes) is drawn on top of the paths; the IAFC path (blue "
        "dashes) lies on the AFC path (wide orange band) everywhere. The insets magnify the x-y plane "
        "around the reference point (+) at the end of the run, in millimetres from it; the markers "
        "show where each robot is at that instant. (c, d): distance "
        "between the robot and its reference point, log scale; grey: the metric window of Table 1 "
        "(t ≥ 5 s)."),
    "fig6_x_error": (
        "Figure 6. Track error in x, e<sub>x</sub> = x<sub>r</sub> − x (the paper's Fig. 6), without "
        "(left) and with (right) disturbance. Top: every controller; middle: IAFC and AFC magnified "
        "over the metric window; bottom: IAFC − AFC{diff_x}."),
    "fig7_y_error": (
        "Figure 7. Track error in y, e<sub>y</sub> = y<sub>r</sub> − y (the paper's Fig. 7), panels "
        "as in Figure 6{diff_y}."),
    "fig8_heading_error": (
        "Figure 8. Orientation error e<sub>φ</sub> = φ<sub>r</sub> − φ, wrapped (the paper's Fig. 8), "
        "panels as in Figure 6{diff_phi}."),
    "fig9_inertia": (
        "Figure 9 (not in the paper). The estimated inertia IN of the AFC loop: IAFC's fuzzy "
        "IN<sub>r</sub>, IN<sub>l</sub> against AFC's fixed 0.24 kg·m², without (left) and with "
        "(right) disturbance. (a, d): the whole fuzzy band 0.12–0.36 kg·m² (shaded); (b, e): "
        "magnified; (c, f): the fuzzy system's input, the heading error. {in_text}"),
    "fig10_torques": (
        "Figure 10 (not in the paper). Motor torques τ of IAFC and AFC per wheel with the disturbance "
        "torque τ<sub>d</sub> and IAFC's estimate of it τ<sub>d</sub><sup>&#42;</sup>; with the "
        "disturbance the three agree to a few hundredths of a N·m and lie on one another, so the third "
        "row shows what the loop leaves: the net torque τ − τ<sub>d</sub> that moves the robot and the "
        "estimate's error τ<sub>d</sub><sup>&#42;</sup> − τ<sub>d</sub>; bottom: IAFC − AFC. The motor "
        "torque follows the disturbance: the AFC loop cancels it, with a fixed or a fuzzy IN alike."),
    "fig11_in_latency": (
        "Figure 11 (not in the paper). Average deviation with the paper's disturbance when the "
        "acceleration reading is late, for fixed IN (AFC) and the fuzzy IN (IAFC); dark cells: the "
        "loop diverged. The stable range of IN shrinks with the latency; the fuzzy IN, centred on "
        "0.24 kg·m², diverges with the fixed IN of 0.24 kg·m²."),
    "beyond_paper": (
        "Figure 12 (not in the paper). Average deviation of every controller under other loading and "
        "operating conditions (in-process loop, log scale); the first group is without disturbance."),
}


def _fmt(v: float) -> str:
    return "diverged" if not math.isfinite(v) else f"{v:.3f}"


def _figure(lines: list[str], stem: str, alt: str, **fill) -> None:
    lines += ["", f"![{alt}]({stem}.png)", "",
              f"*{CAPTIONS[stem].format(**fill)} [PDF]({stem}.pdf)*", ""]


def _in_stats(results: dict) -> str:
    parts = {}
    for cond in ("without", "with"):
        r = results[("IAFC", cond)]
        vals = np.concatenate([r["controller.IN_r"][1:], r["controller.IN_l"][1:]])
        w = r["time"][1:] >= 5.0
        win = np.concatenate([r["controller.IN_r"][1:][w], r["controller.IN_l"][1:][w]])
        parts[cond] = (f"IN stays between {vals.min():.4f} and {vals.max():.4f} kg·m² (at most "
                       f"{100 * np.max(np.abs(vals - 0.24)) / 0.24:.1f} % from 0.24 kg·m²), and between "
                       f"{win.min():.4f} and {win.max():.4f} kg·m² in the metric window")
    if parts["without"] == parts["with"]:
        return f"With and without disturbance alike, {parts['with']}."
    return f"Without disturbance {parts['without']}; with disturbance {parts['with']}."


def _heading_stats(results: dict) -> tuple[float, float]:
    """Peak |heading error| of IAFC with disturbance, and its largest value in the metric window [rad]."""
    from .figures import error_of

    r = results[("IAFC", "with")]
    e = np.abs(error_of(r, "phi"))
    return float(e.max()), float(e[r["time"] >= 5.0].max())


def _diff_text(results: dict, kind: str) -> str:
    from .figures import error_of

    worst = max(float(np.max(np.abs(error_of(results[("IAFC", c)], kind) - error_of(results[("AFC", c)], kind))))
                for c in ("without", "with"))
    return (f", at most {worst * 1e6:.1f} µrad" if kind == "phi" else f", at most {worst * 1e6:.1f} µm")


def build_markdown(metrics: dict, ablation_rows: list[dict], stop: float,
                   beyond: tuple[list[str], list[dict]] | None = None,
                   delay_rows: list[dict] | None = None, results: dict | None = None,
                   runs: list[Path] | None = None, total_time: float | None = None,
                   extra_sections: list[str] | None = None) -> str:
    """The report's Markdown text; ``extra_sections``: Markdown lines put before the assumptions
    (the convergence in the step and the readings of the paper)."""
    lines = _intro_lines(stop, total_time) + _table1_lines(metrics) + _claims_lines(metrics)
    if results is not None:
        lines += _tracking_lines(results)
    lines += _ablation_lines(ablation_rows)
    if delay_rows:
        lines += _delay_lines(delay_rows)
    if beyond is not None:
        lines += _beyond_lines(*beyond)
    if extra_sections:
        lines += extra_sections + [""]
    lines += [*_ASSUMPTIONS, *_files_lines(runs, total_time)]
    return "\n".join(lines) + "\n"


def _intro_lines(stop: float, total_time: float | None) -> list[str]:
    """The title and how the runs were made (with the timing footnote's mark when timed)."""
    from wmr_cosim import __version__

    return ["# Reproduction of Tang, Mailah & Jalil (2006): Table 1 and Figures 5–8", "",
            f"Runs: the co-simulation master over the FMUs, `systems/*_circle.toml`, {stop:g} s at "
            f"h = 1 ms; the studies use the in-process loop, which equals the master to 1e-9. "
            f"Made by wmr-cosim {__version__}" + ("[^timing]." if total_time is not None else "."), ""]


def _table1_lines(metrics: dict) -> list[str]:
    """Table 1, ours beside the paper's."""
    lines = ["## Table 1: percentage deviation from the reference trajectory", "",
             "Mean |error| over t ≥ 5 s, in percent of the largest |reference| (x, y) or of π (heading).", "",
             "| controller | disturbance | x [%] | y [%] | φ [%] | average [%] | paper: x / y / φ / average [%] |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for (ctrl, cond), m in metrics.items():
        paper = " / ".join(f"{v:.2f}" for v in PAPER_TABLE1[(ctrl, cond)])
        lines.append(f"| {ctrl} | {cond} | {m['x_pct']:.3f} | {m['y_pct']:.3f} | {m['phi_pct']:.3f} | "
                     f"{m['avg_pct']:.3f} | {paper} |")
    return lines


def _claims_lines(metrics: dict) -> list[str]:
    """The paper's claims, each against our Table 1."""
    fl = metrics[("F&L", "with")]["avg_pct"] / metrics[("F&L", "without")]["avg_pct"]
    afc = metrics[("AFC", "with")]["avg_pct"] / metrics[("AFC", "without")]["avg_pct"]
    iafc = metrics[("IAFC", "with")]["avg_pct"] / metrics[("IAFC", "without")]["avg_pct"]
    return ["", "## The paper's claims against ours", "",
            f"- F&L degrades with the disturbance: {fl:.3g}× here (paper: about 48×). **Holds.**",
            f"- AFC and IAFC keep their undisturbed error: ×{afc:.2f} and ×{iafc:.2f}. **Holds.**",
            f"- IAFC beats AFC with the disturbance (paper: 0.56 % against 1.03 %): here "
            f"{metrics[('IAFC', 'with')]['avg_pct']:.4f} % against {metrics[('AFC', 'with')]['avg_pct']:.4f} %. "
            "**Does not hold under ideal sensors**: the discrete AFC loop cancels the disturbance for any IN in "
            "(0, 2 λ<sub>min</sub>(M̄)) = (0, 0.659 kg·m²) and the fuzzy IN hardly leaves 0.24 kg·m² when the heading error is a few mrad "
            "(Figures 9 and 10). The ablation below shows where IN matters.",
            "- Our absolute errors without disturbance are well below the paper's (AFC and IAFC about 10×, F&L "
            "far more): the paper's metric, circle and initial conditions are unknown, and our reference heading "
            "is the constraint-consistent one (docs/reproduction.md, model decisions 4 and 5; the section \"Which reading of "
            "the paper gives its magnitudes?\" below measures the alternatives).", ""]


def _tracking_lines(results: dict) -> list[str]:
    """Figures 5-8 (tracking), then Figures 9 and 10 (why IAFC equals AFC)."""
    lines = ["## Figures 5–8: tracking", "",
             "IAFC and AFC coincide to micrometres, so each is drawn to show through the other (AFC a wide "
             "orange band with hollow squares, IAFC blue dashes with dots) and every error figure has an "
             "IAFC − AFC panel. Errors are in millimetres and milliradians; magnified views show them."]
    _figure(lines, "fig5_trajectory", "Fig. 5: circular trajectory tracking")
    _figure(lines, "fig6_x_error", "Fig. 6: track error in x", diff_x=_diff_text(results, "x"))
    _figure(lines, "fig7_y_error", "Fig. 7: track error in y", diff_y=_diff_text(results, "y"))
    _figure(lines, "fig8_heading_error", "Fig. 8: orientation error", diff_phi=_diff_text(results, "phi"))
    peak, window = _heading_stats(results)
    lines += ["## Why IAFC equals AFC here: the estimated inertia and the torques", "",
              "The fuzzy system maps sin(e<sub>φ</sub>) to IN inside 0.12–0.36 kg·m², centred on 0.24 "
              f"kg·m² at zero error. The heading error peaks at {peak * 1e3:.0f} mrad in the start transient "
              f"and stays below {window * 1e3:.1f} mrad in the metric window (IAFC, with disturbance), so IN "
              "stays within a few percent of AFC's fixed 0.24 kg·m², and either value lets the AFC loop "
              "cancel the disturbance."]
    _figure(lines, "fig9_inertia", "IN(t) of IAFC and AFC", in_text=_in_stats(results))
    _figure(lines, "fig10_torques", "motor torques of IAFC and AFC")
    return lines


def _ablation_lines(ablation_rows: list[dict]) -> list[str]:
    """The ablation table: IAFC against AFC's fixed IN under non-ideal conditions."""
    lines = ["## Ablation: when does the fuzzy IN matter? (average %, with disturbance)", "",
             "| condition | IAFC [%] | AFC, fixed IN [%] |", "|---|---:|---:|"]
    for row in ablation_rows:
        lines.append(f"| {row['condition']} | {_fmt(row['IAFC'])} | {_fmt(row['AFC'])} |")
    return lines


def _delay_lines(delay_rows: list[dict]) -> list[str]:
    """The table and Figure 11 of IN against the acceleration-sensor latency."""
    cols = [k for k in delay_rows[0] if k != "delay"]
    lines = ["", "## Where IN matters: acceleration-sensor latency (average %, with disturbance)", "",
             "With ideal sensors any IN in (0, 2 λ<sub>min</sub>(M̄)) cancels the disturbance, so IN hardly matters. A late "
             "acceleration reading shrinks the stable range of IN: then a fixed IN chosen too large "
             "diverges, and the fuzzy IN, centred on the band's middle (0.24 kg·m²), diverges with it. "
             "Neither is an advantage of the fuzzy estimate; a smaller IN is.", "",
             "| reading late by [ms] | " + " | ".join(f"AFC, IN = {c.split()[1]} kg·m² [%]"
                                                     if c.startswith("AFC") else f"{c} [%]" for c in cols) + " |",
             "|---:" * (len(cols) + 1) + "|"]
    for row in delay_rows:
        lines.append(f"| {row['delay']} | " + " | ".join(_fmt(row[c]) for c in cols) + " |")
    _figure(lines, "fig11_in_latency", "average deviation against sensor latency and IN")
    return lines


def _beyond_lines(names: list[str], brows: list[dict]) -> list[str]:
    """The table and figure of every controller under other conditions."""
    lines = ["## Beyond the paper: other loading and operating conditions (average %, in-process loop)", "",
             "RAC alone (no compensation) and a disturbance observer (DOB, 100 rad/s) beside the paper's "
             "three; the first row is without disturbance.", "",
             "| condition | " + " | ".join(f"{n} [%]" for n in names) + " |",
             "|---" + "|---:" * len(names) + "|"]
    for row in brows:
        lines.append(f"| {row['condition']} | " + " | ".join(_fmt(row[n]) for n in names) + " |")
    _figure(lines, "beyond_paper", "every controller under other conditions")
    return lines


_ASSUMPTIONS = (
    "## Assumptions", "",
    "- Circle of radius 1 m about the origin at 0.5 rad/s (v = 0.5 m/s), robot at rest on the reference "
    "posture; heading consistent with the nonholonomic constraint (lags the tangent by asin(d/R)).",
    "- Inertias I<sub>c</sub> = 15.625, I<sub>w</sub> = 0.005, I<sub>m</sub> = 0.0025 kg·m² (not in the "
    "paper); fixed IN = 0.24 kg·m².",
    "- \"With disturbance\" = constant 6 N·m and harmonic 3 sin(0.5 t) + 3, 3 sin(0.5 t + π) + 3 N·m "
    "together.",
    "- Metric: 100 · mean |error| / max |reference| over t ≥ 5 s; heading error wrapped, divided by π.",
    "- RAC gains all 10; α = 1 on the feedback part of the lateral command (docs/reproduction.md, decision 5).",
    "- F&L gains k<sub>1</sub> = 5 1/s, k<sub>2</sub> = 25 1/m², k<sub>3</sub> = 10 1/m, "
    "k<sub>4</sub> = 20 1/s (not in the paper).", "")


def _files_lines(runs: list[Path] | None, total_time: float | None) -> list[str]:
    """What the report folder holds, and the timing footnote."""
    lines = ["## Files", "",
             "- `table1.csv`: Table 1; `timings.csv`: seconds per part of this report.",
             "- `fig*.png`, `beyond_paper.png`: the figures (PNG, 200 dpi), each with a vector copy (`.pdf`).",
             "- `report.md`, `report.html`; `report_screenshot.png`: this page in headless Chromium (when "
             "Chromium is installed)."]
    if runs:
        size = sum(p.stat().st_size for p in runs)
        lines.append(f"- `runs/`: the {len(runs)} Table 1 runs, every recorded variable at every step, "
                     f"{size / 1e6:.0f} MB of CSV in all ({', '.join(f'`{p.name}` {p.stat().st_size / 1e6:.1f} MB' for p in runs)}). "
                     f"`wmr-cosim plot runs/{example_run(runs).name}` draws one; delete the folder if you do not "
                     "need them.")
    lines.append("- `fmus/`: the FMUs the runs used.")
    if total_time is not None:
        lines += ["", f"[^timing]: The runs, figures and this report took {total_time:.0f} s on this machine; "
                      "the time of each part is in `timings.csv`."]
    return lines


# -- HTML ----------------------------------------------------------------------------------------

PAGE = string.Template("""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="wmr-cosim $version (Python-Markdown)">
<title>$title</title>
<style>
body { font-family: "DejaVu Serif", Georgia, serif; line-height: 1.45; color: #1a1a1a;
       max-width: 62rem; margin: 2rem auto; padding: 0 1.2rem; }
h1, h2 { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; line-height: 1.2; }
h1 { font-size: 1.6rem; } h2 { font-size: 1.25rem; margin-top: 2.2rem; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 0.92rem;
        font-variant-numeric: tabular-nums; }
th, td { padding: 0.25rem 0.6rem; border-bottom: 1px solid #ddd; }
thead th { border-top: 2px solid #333; border-bottom: 1.5px solid #333; background: #f4f4f4; }
tbody tr:last-child td { border-bottom: 2px solid #333; }
figure { margin: 1.5rem 0; }
figure img { display: block; width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 0.9rem; color: #333; margin-top: 0.4rem; }
code { font-size: 0.9em; }
.footnote { font-size: 0.85rem; color: #444; }
</style>
</head>
<body>
$body
</body>
</html>
""")


class FigureExtension:
    """Python-Markdown extension: an image paragraph followed by an italic paragraph starting
    with "Figure" becomes ``<figure><img><figcaption>``."""

    @staticmethod
    def make():
        from markdown.extensions import Extension
        from markdown.treeprocessors import Treeprocessor

        class Figures(Treeprocessor):
            def run(self, root):
                children = list(root)
                for img_p, cap_p in zip(children, children[1:]):
                    if img_p.tag != "p" or len(img_p) != 1 or img_p[0].tag != "img" or (img_p.text or "").strip():
                        continue
                    if cap_p.tag != "p" or len(cap_p) != 1 or cap_p[0].tag != "em" or (cap_p.text or "").strip():
                        continue
                    em = cap_p[0]
                    if not (em.text or "").startswith("Figure"):
                        continue
                    img_p.tag = "figure"
                    caption = etree.SubElement(img_p, "figcaption")
                    caption.text, caption.tail = em.text, None
                    for child in list(em):
                        caption.append(child)
                    root.remove(cap_p)

        class Ext(Extension):
            def extendMarkdown(self, md):
                md.treeprocessors.register(Figures(md), "wmr_figures", 5)

        return Ext()


def markdown_to_html(md_text: str) -> str:
    """report.md as a standalone HTML page."""
    import markdown

    from wmr_cosim import __version__

    body = markdown.markdown(md_text, extensions=["tables", "footnotes", "attr_list", FigureExtension.make()],
                             output_format="html")
    title = next((line[2:] for line in md_text.splitlines() if line.startswith("# ")), "wmr-cosim report")
    return PAGE.substitute(body=body, title=title, version=__version__)


def write_report(out: Path, metrics: dict, ablation_rows: list[dict], stop: float,
                 beyond: tuple[list[str], list[dict]] | None = None,
                 delay_rows: list[dict] | None = None, results: dict | None = None,
                 runs: list[Path] | None = None, total_time: float | None = None,
                 extra_sections: list[str] | None = None) -> tuple[Path, Path]:
    """Write report.md and report.html into ``out``; returns both paths."""
    md = build_markdown(metrics, ablation_rows, stop, beyond, delay_rows, results, runs, total_time,
                        extra_sections)
    md_path = out / "report.md"
    md_path.write_text(md, encoding="utf-8")
    html_path = out / "report.html"
    html_path.write_text(markdown_to_html(md), encoding="utf-8")
    return md_path, html_path
