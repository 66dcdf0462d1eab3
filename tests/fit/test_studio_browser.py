"""`hairfit studio` in a real browser (issue 35): Playwright drives headless Chromium.

One test walks the animator's path on a shipped frame: click the face, wait for the locks,
fit (draft), move a slider and see the 3D view change, export a GLB and get the download;
then the refusals (a path outside the folder, a malformed upload, an unreadable frame)
each show their message in the page while the fit stays on disk. Screenshots go to
`$HAIRFIT_TEST_ARTIFACTS` (default `.test-artifacts/` at the repository's root).
Skipped where Chromium or Playwright is missing (CI installs both).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
FRAME = ROOT / "data" / "hairstyles" / "cel_000.png"
FACE = (168.2, 244.6)  # from cel_000.json
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARTIFACTS = Path(os.environ.get("HAIRFIT_TEST_ARTIFACTS", ROOT / ".test-artifacts")) / "studio"

pytestmark = [
    pytest.mark.skipif(CHROMIUM is None, reason="no Chromium installed (apt-get install chromium)"),
    pytest.mark.filterwarnings("ignore::ResourceWarning"),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def studio(tmp_path):
    pytest.importorskip("viser")
    shutil.copy(FRAME, tmp_path / FRAME.name)
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    port = _free_port()
    log = open(tmp_path / "studio.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "fit.cli", "studio", FRAME.name, "--port", str(port)],
        cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    deadline = time.time() + 90
    while time.time() < deadline:
        if proc.poll() is not None:
            break
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                break
        time.sleep(0.3)
    try:
        assert proc.poll() is None, (tmp_path / "studio.log").read_text()
        yield f"http://127.0.0.1:{port}", tmp_path
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def _canvas(page) -> np.ndarray:
    import cv2

    png = page.locator("canvas").first.screenshot()
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).astype(np.float32)


def _row(page, label: str):
    """The panel row of the control labelled `label` (viser's labels point at no input)."""
    return page.locator("label", has_text=label).locator(
        "xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]"
    )


def test_studio_segment_fit_edit_export_and_refusals(studio):
    sync_api = pytest.importorskip("playwright.sync_api")
    from fit.studio.app import VIEW_FILL

    url, folder = studio
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"],
        )
        page = browser.new_page(viewport={"width": 1280, "height": 800}, accept_downloads=True)
        page.goto(url)
        page.wait_for_selector("canvas", timeout=60_000)
        page.get_by_text("Click the face on the drawing").wait_for(timeout=60_000)
        time.sleep(3)  # the drawing reaches the page after the panel
        page.screenshot(path=ARTIFACTS / "1_opened.png")

        # The face click: the drawing's view puts the frame's height at VIEW_FILL of the
        # canvas, centred.
        box = page.locator("canvas").first.bounding_box()
        k = VIEW_FILL * box["height"] / 384
        x = box["x"] + box["width"] / 2 + (FACE[0] - 192) * k
        y = box["y"] + box["height"] / 2 + (FACE[1] - 192) * k
        page.mouse.click(x, y)
        page.get_by_text("locks found on frame 0").wait_for(timeout=60_000)
        assert page.get_by_text("Error").count() == 0
        page.screenshot(path=ARTIFACTS / "2_segmented.png")

        page.get_by_role("button", name="Fit this frame").click()
        page.get_by_text("fitted 1 frame").wait_for(timeout=400_000)
        assert (folder / "hairstyle.json").exists()
        assert (folder / "hairstyle.studio.json").exists()
        time.sleep(2)
        page.screenshot(path=ARTIFACTS / "3_fitted.png")
        before = _canvas(page)

        # A slider move (u of the selected lock, to its end: no split) re-renders the view.
        saved = (folder / "hairstyle.json").read_bytes()
        thumb = _row(page, "u (split)").get_by_role("slider")
        thumb.focus()
        page.keyboard.press("Home")
        time.sleep(2)
        after = _canvas(page)
        page.screenshot(path=ARTIFACTS / "4_slider_moved.png")
        changed = np.abs(after - before).max(axis=2) > 30
        assert changed.mean() > 0.001, "the 3D view did not change after the slider moved"
        assert (folder / "hairstyle.json").read_bytes() != saved, "the edit was not saved"

        with page.expect_download(timeout=60_000) as download:
            page.get_by_role("button", name="Export GLB").click()
        glb = Path(download.value.path()).read_bytes()
        assert glb[:4] == b"glTF" and len(glb) > 1000
        assert (folder / "export" / "hairstyle.glb").exists()

        # Refusals: each one message in the page, nothing lost.
        fitted = (folder / "hairstyle.json").read_bytes()
        path_box = _row(page, "Frame path").locator("input")
        for typed, words in (("../outside.png", "outside the studio's folder"),
                             ("broken.png", "broken.png")):  # fmt: skip
            path_box.fill(typed)
            page.get_by_role("button", name="Open the frame").click()
            page.get_by_text(words).first.wait_for(timeout=20_000)
        page.locator("input[type=file]").first.set_input_files(
            {"name": "bad.png", "mimeType": "image/png", "buffer": b"not an image at all"}
        )
        page.get_by_text("not a readable image").first.wait_for(timeout=20_000)
        page.screenshot(path=ARTIFACTS / "5_refusals.png")
        assert (folder / "hairstyle.json").read_bytes() == fitted
        assert not (folder / "uploads" / "bad.png").exists()
        browser.close()
