"""A self-contained HTML report of an evaluation: score tables and embedded PNG maps and plots.

The maps are those an analyst reads to find why a score is low: dDSM (where
roofs are too high or low), the TP/FN/FP map (missed or invented buildings),
the per-building IoU histogram and the roof-shape confusion matrix.
"""
from __future__ import annotations

import base64
import html
import io
import math
from typing import Optional

import numpy as np

from .metrics import ReconstructionScores, apply_alignment, error_class_map
from ..io.files import atomic_output
from ..point_cloud import ROOF_SHAPES

PAPER_SCORES = {  # the paper's Table 4 (AOI 1 and 2, against airborne lidar)
    "AOI 1": dict(comp_2d=0.83, corr_2d=0.84, iou_2d=0.71, comp_3d=0.82, corr_3d=0.82, iou_3d=0.70),
    "AOI 2": dict(comp_2d=0.77, corr_2d=0.85, iou_2d=0.69, comp_3d=0.83, corr_3d=0.89, iou_3d=0.75),
}
SCORE_KEYS = ("comp_2d", "corr_2d", "iou_2d", "comp_3d", "corr_3d", "iou_3d")
ERROR_COLOURS = ("#ffffff", "#eeeeee", "#2ca02c", "#1f77b4", "#d62728")  # nodata TN TP FN FP


def _figure_png(fig) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90, bbox_inches="tight")
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _figure(figsize):
    """A Figure on its own Agg canvas: no pyplot, so no GUI backend and safe off the main thread."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot(1, 1, 1)


def ddsm_map_png(ddsm: np.ndarray, limit_m: Optional[float] = None) -> str:
    """dDSM = test - reference, red where the model is too high, blue where too low."""
    finite = np.abs(ddsm[np.isfinite(ddsm)])
    if limit_m is None:
        limit_m = float(np.percentile(finite, 98)) if finite.size else 1.0
    limit_m = max(limit_m, 0.1)
    fig, ax = _figure((8, 6.5))
    image = ax.imshow(ddsm, cmap="RdBu_r", vmin=-limit_m, vmax=limit_m, interpolation="nearest")
    fig.colorbar(image, ax=ax, label="test DSM - reference DSM (m)")
    ax.set_title("Height error dDSM")
    ax.set_axis_off()
    return _figure_png(fig)


def error_class_map_png(classes: np.ndarray) -> str:
    """Categorical TP (green) / FN (blue) / FP (red) map of the building masks."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    fig, ax = _figure((8, 6.5))
    ax.imshow(classes, cmap=ListedColormap(ERROR_COLOURS), vmin=-0.5, vmax=4.5, interpolation="nearest")
    names = ("no data", "background", "TP", "FN (missed)", "FP (extra)")
    ax.legend(handles=[Patch(color=c, label=n) for c, n in zip(ERROR_COLOURS, names)][1:],
              loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title("Building mask: TP / FN / FP")
    ax.set_axis_off()
    return _figure_png(fig)


def iou_histogram_png(per_building) -> str:
    """Histogram of the 2D IoU of each reference building with its best match."""
    iou = [b["iou_2d"] for b in per_building if b["ref_building"] > 0 and _finite(b["iou_2d"])]
    fig, ax = _figure((5, 3.2))
    ax.hist(iou, bins=np.linspace(0, 1, 21), color="#1f77b4", edgecolor="white")
    ax.axvline(0.5, color="#d62728", linestyle="--", label="match threshold 0.5")
    ax.set_xlabel("2D IoU per reference building")
    ax.set_ylabel("buildings")
    from matplotlib.ticker import MaxNLocator
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    return _figure_png(fig)


def confusion_png(confusion: np.ndarray) -> str:
    """Row-normalised roof-shape confusion matrix with point counts."""
    confusion = np.asarray(confusion)
    rows = confusion.sum(axis=1, keepdims=True)
    norm = np.where(rows > 0, confusion / np.maximum(rows, 1), 0.0)
    fig, ax = _figure((4.6, 4))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for (i, j), n in np.ndenumerate(confusion):
        ax.text(j, i, f"{n}\n{norm[i, j]:.0%}", ha="center", va="center", fontsize=8,
                color="white" if norm[i, j] > 0.5 else "black")
    ax.set_xticks(range(len(ROOF_SHAPES)), labels=ROOF_SHAPES, rotation=30)
    ax.set_yticks(range(len(ROOF_SHAPES)), labels=ROOF_SHAPES)
    ax.set_xlabel("predicted")
    ax.set_ylabel("truth")
    ax.set_title("Roof shape confusion (points)")
    return _figure_png(fig)


def _finite(v) -> bool:
    return v is not None and isinstance(v, (int, float, np.floating)) and math.isfinite(float(v))


def _fmt(v, digits: int = 3) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.{digits}f}" if _finite(v) else "-"


def _table(header, rows) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def report_html(scores: ReconstructionScores, images: dict, title: str) -> str:
    """The HTML text: summary against the paper, images, per-building table."""
    summary = [["this run"] + [_fmt(getattr(scores, k), 2) for k in SCORE_KEYS]]
    summary += [[f"paper {aoi}"] + [_fmt(v[k], 2) for k in SCORE_KEYS] for aoi, v in PAPER_SCORES.items()]
    facts = [["height error (68th pct of |dDSM|)", _fmt(scores.height_error_68_m, 2) + " m"],
             ["reference / test / matched buildings (IoU >= 0.5)",
              f"{scores.n_ref_buildings} / {scores.n_test_buildings} / {scores.n_matched}"],
             ["alignment applied dx, dy, dz", ", ".join(_fmt(v, 2) for v in scores.shift_m) + " m"]]
    if scores.shape_accuracy is not None:
        facts.append(["roof-shape accuracy (points)", f"{100 * scores.shape_accuracy:.1f} %"])
        if scores.shape_recall is not None:
            facts += [[f"recall {name}", _fmt(r, 3)] for name, r in zip(ROOF_SHAPES, scores.shape_recall)]
    facts += [[k, _fmt(v, 1)] for k, v in scores.counts.items()]
    keys = ("ref_building", "test_building", "matched", "area_ref_m2", "area_test_m2", "fn_area_m2",
            "fp_area_m2", "iou_2d",
            "comp_3d", "corr_3d", "iou_3d", "height_error_68_m")
    worst_first = sorted(scores.per_building, key=lambda b: b["iou_2d"] if _finite(b["iou_2d"]) else -1.0)
    buildings = [[_fmt(b[k], 2) for k in keys] for b in worst_first]
    figures = "".join(f'<figure><img alt="{html.escape(name)}" src="data:image/png;base64,{png}">'
                      f"<figcaption>{html.escape(name)}</figcaption></figure>"
                      for name, png in images.items())
    style = ("body{font-family:sans-serif;margin:1.5em;color:#222}table{border-collapse:collapse;"
             "margin:0.6em 0 1.2em}td,th{border:1px solid #bbb;padding:2px 8px;text-align:right}"
             "th{background:#eee}figure{display:inline-block;margin:0.5em;vertical-align:top}"
             "figcaption{text-align:center;font-size:0.9em}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body><h1>{html.escape(title)}</h1>"
            "<h2>Completeness, correctness and IoU (Bosch et al. 2017)</h2>"
            + _table(("",) + SCORE_KEYS, summary) + _table(("figure", "value"), facts)
            + f"<h2>Maps and plots</h2>{figures}"
            + f"<h2>Per building (worst 2D IoU first)</h2>{_table(keys, buildings)}</body></html>")


def write_evaluation_report(path_html: str, scores: ReconstructionScores,
                            ref_dsm: Optional[np.ndarray] = None, test_dsm: Optional[np.ndarray] = None,
                            ref_mask: Optional[np.ndarray] = None, test_mask: Optional[np.ndarray] = None,
                            valid: Optional[np.ndarray] = None,
                            title: str = "RoofRecon evaluation") -> str:
    """Write the report (maps drawn from the rasters given, after the scores' alignment); returns the path."""
    images = {}
    moved = tuple(scores.shift_cells) != (0, 0) or scores.shift_m[2] != 0.0
    if moved and test_dsm is not None and test_mask is not None:
        test_dsm, test_mask, _ = apply_alignment(test_dsm, test_mask, None, *scores.shift_cells,
                                                 scores.shift_m[2])
    if ref_dsm is not None and test_dsm is not None:
        buildings = np.ones(np.shape(ref_dsm), bool)
        if ref_mask is not None and test_mask is not None:
            buildings = ref_mask | test_mask
        ddsm = np.where(buildings, np.asarray(test_dsm, np.float64) - ref_dsm, np.nan)
        images["dDSM error map (building cells)"] = ddsm_map_png(ddsm)
    if ref_mask is not None and test_mask is not None:
        ok = np.ones(np.shape(ref_mask), bool) if valid is None else valid
        images["TP / FN / FP map"] = error_class_map_png(error_class_map(ref_mask, test_mask, ok))
    if scores.per_building:
        images["Per-building IoU histogram"] = iou_histogram_png(scores.per_building)
    if scores.confusion is not None:
        images["Roof shape confusion matrix"] = confusion_png(scores.confusion)
    text = report_html(scores, images, title)
    with atomic_output(path_html) as tmp:
        with open(tmp, "w", encoding="utf-8") as out:
            out.write(text)
    return path_html
