"""report.html in a real browser: the smoke run's index and scene page in headless Chromium,
flipped with the keyboard, zoomed, exposed and switched to the error view; the shown pixels are
checked against the Python tone map and error image of the same EXR, and every request the
page makes must stay inside its folder."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.eval.metrics import relative_error_image
from pipeline.eval.report.figures import ERROR_COLORMAP, ERROR_RANGE, false_colour
from pipeline.eval.report.html import VIEW_DIR, scene_entries, write_view_data
from pipeline.imaging import tonemap
from pipeline.storage.exr import read_layer
from tests.eval.browser import chromium, requested_urls


def _wait(driver, script: str, want, timeout: float = 20.0):
    end = time.monotonic() + timeout
    got = None
    while time.monotonic() < end:
        got = driver.execute_script(script)
        if got == want:
            return got
        time.sleep(0.05)
    raise AssertionError(f"{script!r} is {got!r}, waited {timeout} s for {want!r}")


def _shown_pixels(driver) -> np.ndarray:
    """The native-resolution pixels of the shown image (the page's hidden canvas), RGB."""
    flat = driver.execute_script(
        "const c = document.getElementById('pixels');"
        "return Array.from(c.getContext('2d').getImageData(0, 0, c.width, c.height).data);")
    w, h = driver.execute_script("return [IRF_PAGE.width, IRF_PAGE.height];")
    return np.asarray(flat, np.uint8).reshape(h, w, 4)[..., :3]


def _close(a: np.ndarray, b: np.ndarray, tol: int) -> float:
    """The share of pixels whose every channel is within ``tol`` codes."""
    return float(np.mean(np.all(np.abs(a.astype(int) - b.astype(int)) <= tol, axis=2)))


def _inside(urls: list[str], folder: Path) -> list[str]:
    """The URLs that are not files under ``folder``."""
    prefix = folder.resolve().as_uri() + "/"
    return [u for u in urls if not u.startswith(prefix)]


def test_view_data_round_trips_through_float16(tmp_path):
    img = np.array([[[0.0, 1.5, 1e4], [np.inf, np.nan, -2.0]]], np.float32)
    path = write_view_data(tmp_path, "m", img)
    text = path.read_text()
    assert text.startswith('IRF_DATA("m",2,1,"') and text.endswith('");\n')
    import base64

    b64 = text.split('"')[3]
    back = np.frombuffer(base64.b64decode(b64), "<f2").astype(np.float32).reshape(1, 2, 3)
    assert np.allclose(back[0, 0], img[0, 0], rtol=1e-3)
    assert np.isinf(back[0, 1, 0]) and np.isnan(back[0, 1, 1]) and back[0, 1, 2] == -2.0


def test_write_report_writes_every_budgets_image_and_a_tab_for_each(tmp_path):
    """The report's viewer: each method at each budget (the smaller budgets from
    ``budget_images``) has its EXR, its pixel script and a tab, in the baseline-first order;
    the index links the scene's page; a budget index out of range writes nothing."""
    import re

    from pipeline.eval.metrics import rmse
    from pipeline.eval.report import MethodResult, ReferenceResult, build_report, write_report
    from pipeline.eval.report.html import write_index_page
    from pipeline.eval.stage import scene_summary

    rng = np.random.default_rng(3)
    ref = rng.uniform(0.1, 2.0, size=(6, 8, 3))
    results, finals, earlier = [], {}, {}
    for name in ("sdtree", "pt"):
        for k, budget in enumerate((1.0, 2.0)):
            img = ref * rng.uniform(0.5, 1.5, size=ref.shape)
            results.append(MethodResult(name, budget, budget, 4, rmse(img, ref), 0.0))
            (finals.__setitem__(name, img) if k == 1
             else earlier.setdefault(name, {}).__setitem__(0, img))
    report = build_report("s", ReferenceResult(64, 0.01), results, resolution=(8, 6))
    with pytest.raises(ValueError, match="budget index 1"):
        write_report(tmp_path, report, finals, ref, {}, (1, 1), budget_images={"pt": {1: ref}})
    assert list(tmp_path.iterdir()) == []
    write_report(tmp_path, report, finals, ref, {}, (1, 1), budget_images=earlier)
    for key in ("pt", "pt.b0", "sdtree", "sdtree.b0", "reference"):
        assert (tmp_path / VIEW_DIR / f"{key}.js").is_file()
    np.testing.assert_array_equal(read_layer(tmp_path / "images" / "pt.b0.exr", "rgb"),
                                  earlier["pt"][0].astype(np.float32))
    page = (tmp_path / "report.html").read_text()
    assert re.findall(r'data-key="([^"]+)"', page) == ["reference", "pt.b0", "pt", "sdtree.b0",
                                                        "sdtree"]
    assert "<script src" not in page and "http" not in page  # nothing from the network
    (tmp_path / VIEW_DIR / "sdtree.b0.js").unlink()  # a missing image gets no tab
    assert "sdtree.b0" not in [e["key"] for e in scene_entries(report, tmp_path)]
    index = write_index_page(tmp_path.parent, "t",
                             [("s", tmp_path, report, scene_summary(report))])
    text = index.read_text()
    assert f'href="{tmp_path.name}/report.html"' in text
    sd = {e["budget_s"]: e["rmse"] for e in report["methods"]["sdtree"]}
    pt = {e["budget_s"]: e["rmse"] for e in report["methods"]["pt"]}
    assert f"<td>{sd[2.0]:.3g} ({sd[2.0] / pt[2.0]:.2f})</td>" in text
    assert f"<td>{pt[2.0]:.3g}</td>" in text  # no ratio on the baseline's own row


def test_report_html_rewrites_a_folder_and_names_a_bad_one(tmp_path, repo_root):
    import shutil
    import subprocess
    import sys

    from pipeline.eval.report import ReferenceResult, build_report, write_report
    from pipeline.eval.report.data import MethodResult

    ref = np.ones((4, 4, 3))
    report = build_report("s", ReferenceResult(8, 0.1),
                          [MethodResult("pt", 1.0, 1.0, 4, 0.1, 0.1)], resolution=(4, 4))
    write_report(tmp_path / "r", report, {"pt": ref * 2}, ref, {}, (0, 0))
    shutil.rmtree(tmp_path / "r" / VIEW_DIR)
    (tmp_path / "r" / "report.html").unlink()
    r = subprocess.run([sys.executable, "-m", "pipeline", "report-html", str(tmp_path / "r"),
                        str(tmp_path / "none")], capture_output=True, text=True, cwd=repo_root)
    assert r.returncode == 2 and f"{tmp_path / 'none' / 'report.json'}" in r.stderr
    assert (tmp_path / "r" / "report.html").is_file()  # the good folder before it is kept
    assert (tmp_path / "r" / VIEW_DIR / "pt.js").is_file()


@pytest.mark.slow
def test_the_smoke_runs_viewer_flips_zooms_and_stays_in_its_folder(smoke_run, tmp_path):
    root, done = smoke_run
    assert done.returncode == 0, done.stderr
    ev = (root / "eval").resolve()
    index = ev / "report.html"
    assert index.is_file()
    (task,) = json.loads((ev / "index.json").read_text())["tasks"].values()
    folder = ev / task
    page = folder / "report.html"
    report = json.loads((folder / "report.json").read_text())
    entries = scene_entries(report, folder)
    methods = [e for e in entries if e["kind"] == "method"]
    names = list(dict.fromkeys(e["method"] for e in methods))
    assert len(names) >= 2
    # Every method at every budget is on the page (the smoke run has two budgets).
    assert {e["key"] for e in methods} == {
        n if k == len(report["budgets"]) - 1 else f"{n}.b{k}"
        for n in report["methods"] for k in range(len(report["budgets"]))}
    # The second method's first image, its place in the tabs and its own numbers.
    second = next(i for i, e in enumerate(entries) if e.get("method") == names[1])
    assert second < 9
    want = entries[second]
    stem = want["key"]

    driver = chromium(tmp_path / "chromium")
    try:
        driver.get("about:blank")
        requested_urls(driver)  # the browser's own start page is not the report's
        driver.get(index.as_uri())
        link = driver.find_element("css selector", "#index h2 a")
        assert link.get_attribute("href") == page.as_uri()
        outside = _inside(requested_urls(driver), ev)
        assert not outside, outside
        link.click()
        _wait(driver, "return document.getElementById('view').dataset.shown", entries[0]["key"])
        first_numbers = driver.find_element("id", "numbers").text
        body = driver.find_element("tag name", "body")
        zoom0 = float(driver.execute_script(
            "return document.getElementById('view').dataset.zoom"))

        # Zoom in twice and pan by dragging; the flip must keep the spot.
        body.send_keys("+")
        body.send_keys("+")
        from selenium.webdriver import ActionChains

        view = driver.find_element("id", "view")
        ActionChains(driver).move_to_element(view).click_and_hold().move_by_offset(40, 25) \
            .release().perform()
        zoom = driver.execute_script("return document.getElementById('view').dataset.zoom")
        pan = driver.execute_script("return document.getElementById('view').dataset.pan")
        assert float(zoom) == pytest.approx(4 * zoom0, rel=1e-3)

        body.send_keys(str(second + 1))  # key n shows the n-th image
        _wait(driver, "return document.getElementById('view').dataset.shown", stem)
        assert driver.execute_script("return document.getElementById('view').dataset.zoom") \
            == zoom
        assert driver.execute_script("return document.getElementById('view').dataset.pan") \
            == pan
        numbers = driver.find_element("id", "numbers").text
        assert numbers != first_numbers
        for label, value in want["numbers"]:
            assert f"{label} {value}" in numbers
        rep0 = next(r for r in report["methods"][names[1]][0].get("repeats", [])
                    if r["repeat"] == 0)
        assert f"{float(rep0['rmse']):.3g}" in numbers
        assert names[1] in driver.find_element("id", "shown-label").text

        # The shown pixels are that method's image, tone-mapped as the report's PNGs are.
        img = read_layer(folder / "images" / f"{stem}.exr", "rgb")
        assert _close(_shown_pixels(driver), tonemap(img), 1) > 0.99
        assert _close(_shown_pixels(driver), tonemap(read_layer(
            folder / "images" / "reference.exr", "rgb")), 1) < 0.9

        # Exposure: +1 stop is the tone map at twice the exposure.
        body.send_keys("e")
        body.send_keys("e")
        _wait(driver, "return document.getElementById('view').dataset.exposure", "1")
        assert _close(_shown_pixels(driver), tonemap(img, 2.0), 1) > 0.99

        # The next image with the arrow key; then the error view, the Python error image.
        body.send_keys("\ue015")  # ArrowDown
        nxt = entries[second + 1]["key"]
        _wait(driver, "return document.getElementById('view').dataset.shown", nxt)
        body.send_keys("x")
        _wait(driver, "return document.getElementById('view').dataset.mode", "error")
        ref = read_layer(folder / "images" / "reference.exr", "rgb")
        err = relative_error_image(read_layer(folder / "images" / f"{nxt}.exr", "rgb"), ref)
        assert _close(_shown_pixels(driver), false_colour(err, *ERROR_RANGE,
                                                          ERROR_COLORMAP), 6) > 0.98
        errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        assert not errors, errors
        outside = _inside(requested_urls(driver), folder)
        assert not outside, outside
        # The page loaded pixel scripts only on demand: not every image's.
        shown = driver.execute_script(
            "return Array.from(document.scripts).filter(s => s.src).map(s => s.src)")
        assert all(f"/{VIEW_DIR}/" in s for s in shown)
    finally:
        driver.quit()


def test_bench_viewer_times_every_flip(tmp_path, repo_root):
    import subprocess
    import sys

    from pipeline.eval.report import ReferenceResult, build_report, write_report
    from pipeline.eval.report.data import MethodResult

    chromium(tmp_path / "probe").quit()  # skips where no browser can start
    rng = np.random.default_rng(1)
    ref = rng.uniform(0.2, 1.0, size=(9, 12, 3))
    results = [MethodResult(n, b, b, 4, 0.1, 0.1) for n in ("pt", "sdtree") for b in (1.0, 2.0)]
    report = build_report("s", ReferenceResult(8, 0.1), results, resolution=(12, 9))
    write_report(tmp_path / "r", report, {"pt": ref * 2, "sdtree": ref / 2}, ref, {}, (0, 0),
                 budget_images={"pt": {0: ref * 3}, "sdtree": {0: ref}})
    r = subprocess.run([sys.executable, "-m", "pipeline", "bench", "viewer", "--page",
                        str(tmp_path / "r" / "report.html"), "--json"], capture_output=True,
                       text=True, cwd=repo_root, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["images"] == 5 and out["resolution"] == [12, 9]
    assert 0 < out["flip_s_median"] <= out["flip_s_max"] and out["first_image_s"] > 0
    assert out["view_bytes_total"] < out["folder_bytes"]
    bad = subprocess.run([sys.executable, "-m", "pipeline", "bench", "viewer", "--page",
                          str(tmp_path / "nope.html")], capture_output=True, text=True,
                         cwd=repo_root, timeout=60)
    assert bad.returncode == 2 and "nope.html" in bad.stderr
