"""How aslap opens its reports in a real browser (the tests, benchmarks/bench_report.py):
Debian's chromium, headless, with DESIGN.md's flags. Playwright drives it; it may not
download a browser of its own here, so the executable is named."""

from __future__ import annotations

from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
)


def unavailable() -> str | None:
    """Why a browser cannot be opened here, or None."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Playwright for Python is not installed (pip install -e '.[test]')"
    if not CHROMIUM.is_file():
        return f"no chromium at {CHROMIUM} (apt-get install chromium)"
    return None


def launch(playwright):
    """A headless chromium from a started ``sync_playwright()``."""
    return playwright.chromium.launch(executable_path=str(CHROMIUM), args=list(FLAGS))
