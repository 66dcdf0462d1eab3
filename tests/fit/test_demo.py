"""The demo's report: its light steps run, and every file the page links to exists.
(The fitting steps run in the notebooks' tests and in `hairfit demo` itself.)"""

import re

from fit.demo import extraction_sheet, run_demo, segmentation_step, thesis_gallery


def test_demo_report_links_only_files_it_wrote(tmp_path, monkeypatch):
    monkeypatch.setattr("fit.demo.SEGMENT_STYLES", ("cel", "lineart_alpha"))
    monkeypatch.setattr("fit.demo.SEGMENT_REAL", ("jostc-ponytail-key0_locks.json",))
    report = run_demo(tmp_path, steps=[thesis_gallery, extraction_sheet, segmentation_step])
    page = (tmp_path / "index.html").read_text()
    assert (
        "configurations (fig 3.1, 3.2)</h2>" in page
        and "<h2>Extraction of drawn locks</h2>" in page
        and "<h2>Whole hairstyles split into locks</h2>" in page
    )
    links = re.findall(r"(?:src|href)='([^']+)'", page)
    assert len(links) >= 2 + 2 * 8
    for link in links:
        assert (tmp_path / link).is_file(), link
    assert report.figures["thesis_configurations"] == 8
    assert report.figures["extraction_iou_median"] > 0.95
    assert report.figures["segment_lock_iou_median"] > 0.8
    assert set(report.figures["step_seconds"]) == {
        "thesis_gallery",
        "extraction_sheet",
        "segmentation_step",
    }
