"""``bench viewer``: how fast a report's viewer opens and flips, in headless Chromium.

Opens an eval stage's index page and one scene's ``report.html`` from ``file://`` and times:
the index page's load; the scene page from navigation to its first image shown; each flip (a
key press to the next image shown, every image of the page in turn, once cold: its pixel script
not yet loaded, except the neighbour the page prefetches) and the error view's. Also the bytes a
page loads against what its folder holds. The reference is the page's own load: a flip is an
image's script plus its tone map; ``blank_load_s`` (an empty page) is the browser's and the
driver's own floor under every figure.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from pipeline.errors import InputError


def _wait_shown(driver: Any, key: str, timeout: float = 30.0) -> None:
    """Until the page shows ``key`` ("<image>/<image|error>")."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        if driver.execute_script("return document.getElementById('view').dataset.shown"
                                 " + '/' + document.getElementById('view').dataset.mode") == key:
            return
        time.sleep(0.002)
    raise RuntimeError(f"the viewer did not show {key} within {timeout} s")


def bench_viewer(page: str | Path, index: str | Path | None = None) -> dict[str, Any]:
    """Open ``page`` (a scene's report.html; ``index``: an eval stage's report.html) and time
    it; see the module docstring."""
    from pipeline.eval.report.browser import BrowserUnavailable, open_chromium

    page = Path(page).resolve()
    if not page.is_file():
        raise InputError(f"{page}: no such report page")
    folder = page.parent
    if not (folder / "report.json").is_file():
        raise InputError(f"{folder}: no report.json beside the page")
    try:
        driver = open_chromium(tempfile.mkdtemp(prefix="irf-chromium-"))
    except BrowserUnavailable as e:
        raise InputError(f"bench viewer: {e}") from None
    out: dict[str, Any] = {"page": str(page)}
    try:
        driver.get("about:blank")  # the browser's own start, not the page's
        t0 = time.perf_counter()
        driver.get("about:blank")
        out["blank_load_s"] = time.perf_counter() - t0
        if index is not None:
            t0 = time.perf_counter()
            driver.get(Path(index).resolve().as_uri())
            out["index_load_s"] = time.perf_counter() - t0
        driver.get("about:blank")
        t0 = time.perf_counter()
        driver.get(page.as_uri())
        keys = driver.execute_script("return IRF_PAGE.entries.map(e => e.key)")
        _wait_shown(driver, f"{keys[0]}/image")
        out["first_image_s"] = time.perf_counter() - t0
        body = driver.find_element("tag name", "body")
        flips = []
        for key in keys[1:] + keys[:1]:
            t0 = time.perf_counter()
            body.send_keys("j")
            _wait_shown(driver, f"{key}/image")
            flips.append(time.perf_counter() - t0)
        body.send_keys("j")  # the first method's image, then its error view
        t0 = time.perf_counter()
        body.send_keys("x")
        _wait_shown(driver, f"{keys[1]}/error")
        out["error_view_s"] = time.perf_counter() - t0
        flips.sort()
        out.update({"images": len(keys), "flip_s_median": flips[len(flips) // 2],
                    "flip_s_max": flips[-1],
                    "resolution": driver.execute_script("return [IRF_PAGE.width, "
                                                        "IRF_PAGE.height]")})
    finally:
        driver.quit()
    view = sorted((folder / "view").glob("*.js"))
    out["page_bytes"] = page.stat().st_size
    out["first_image_bytes"] = page.stat().st_size + (folder / "view" / f"{keys[0]}.js").stat(
        ).st_size
    out["view_bytes_total"] = sum(p.stat().st_size for p in view)
    out["folder_bytes"] = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
    return out
