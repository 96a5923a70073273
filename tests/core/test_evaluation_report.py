"""The HTML evaluation report: self-contained, with the maps and plots the scores call for."""
from __future__ import annotations

import base64
import re

import numpy as np

from roofrecon.core.evaluation.metrics import evaluate_reconstruction
from roofrecon.core.evaluation.report import write_evaluation_report


def test_report_embeds_all_plots_and_the_scores(tmp_path):
    dtm = np.zeros((30, 30))
    mask = np.zeros((30, 30), bool)
    mask[5:15, 5:15] = True
    mask[20:26, 18:28] = True
    dsm = np.where(mask, 8.0, 0.0)
    tmask = np.roll(mask, 1, axis=1)
    tdsm = np.where(tmask, 9.0, 0.0)
    s = evaluate_reconstruction(dsm, dtm, mask, tdsm, tmask, 0.5,
                                truth_shapes=np.array([0, 1, 2, 3]), predicted_shapes=np.array([0, 1, 3, 3]))
    path = write_evaluation_report(str(tmp_path / "r" / "report.html"), s, dsm, tdsm, mask, tmask,
                                   title="Scene <7>")
    text = open(path, encoding="utf-8").read()
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert len(images) == 4
    assert all(base64.b64decode(png)[:8] == b"\x89PNG\r\n\x1a\n" for png in images)
    assert "http" not in text.replace("http-equiv", "")        # nothing fetched from outside
    assert "Scene &lt;7&gt;" in text
    assert f"{s.iou_2d:.2f}" in text and "75.0 %" in text
    assert text.count("<tr>") >= 2 + s.n_ref_buildings


def test_report_without_rasters_or_shapes_still_writes(tmp_path):
    dsm = np.zeros((5, 5))
    s = evaluate_reconstruction(dsm, dsm, dsm > 1, dsm, dsm > 1, 1.0)
    path = write_evaluation_report(str(tmp_path / "empty.html"), s)
    text = open(path, encoding="utf-8").read()
    assert "<img" not in text and "</html>" in text
    assert list(tmp_path.iterdir()) == [tmp_path / "empty.html"]   # no temp file left behind
