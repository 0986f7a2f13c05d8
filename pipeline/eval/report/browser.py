"""Headless Chromium for the viewer's test and benchmark: Debian's chromium and chromium-driver
driven by selenium, with the network log on (every request a page makes)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

CHROMIUM = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome")
DRIVER = ("/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver")


class BrowserUnavailable(RuntimeError):
    """selenium, Chromium or its driver is missing; the message says which and how to get it."""


def _first(paths: tuple[str, ...], name: str) -> str | None:
    for p in paths:
        if Path(p).exists():
            return p
    return shutil.which(name)


def open_chromium(user_data: str | Path, width: int = 1400, height: int = 1000) -> Any:
    """A headless Chromium session (selenium's ``webdriver.Chrome``) with a fresh profile in
    ``user_data``; ``BrowserUnavailable`` where it cannot start."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        raise BrowserUnavailable("selenium is not installed (make setup installs it with the "
                                 "dev extra)") from None
    binary, driver = _first(CHROMIUM, "chromium"), _first(DRIVER, "chromedriver")
    if binary is None or driver is None:
        raise BrowserUnavailable("no chromium and chromedriver (Debian: apt-get install "
                                 "chromium chromium-driver; make test's set-up does it as root)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    # Flags of a closed machine: no background connections, no sandbox as root.
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage",
                 f"--user-data-dir={user_data}", f"--window-size={width},{height}"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"performance": "ALL", "browser": "ALL"})
    return webdriver.Chrome(service=Service(executable_path=driver), options=opts)


def requested_urls(driver: Any) -> list[str]:
    """Every URL the page requested since the last call (Network.requestWillBeSent)."""
    urls = []
    for entry in driver.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg.get("method") == "Network.requestWillBeSent":
            urls.append(msg["params"]["request"]["url"])
    return urls
