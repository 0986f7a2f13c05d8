"""The viewer's tests' browser: ``pipeline.eval.report.browser``'s Chromium, or a skip that
says what is missing."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from pipeline.eval.report.browser import BrowserUnavailable, open_chromium, requested_urls

__all__ = ["chromium", "requested_urls"]


def chromium(user_data: Path, width: int = 1400, height: int = 1000) -> Any:
    """A headless Chromium session; the test is skipped, with the reason, where it cannot
    start."""
    try:
        return open_chromium(user_data, width, height)
    except BrowserUnavailable as e:
        pytest.skip(str(e))
