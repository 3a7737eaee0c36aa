"""Real headless Chromium (Debian's /usr/bin/chromium) through Playwright, for app tests and benchmarks.

Flags: no network beyond loopback (field notes: without them Chromium keeps calling home), software
WebGL so viser's scene renders, and a fresh profile per launch that is deleted afterwards.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
]


def have_chromium() -> bool:
    return os.path.exists(CHROMIUM)


@contextlib.contextmanager
def chromium_context(*, width: int = 1500, height: int = 950):
    """A persistent Playwright context on a fresh profile; everything is closed and removed after."""
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="eagle-chromium-")
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, args=ARGS, headless=True,
                viewport={"width": width, "height": height}, accept_downloads=True)
            try:
                yield ctx
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def open_app(ctx, url: str, *, timeout_s: float = 30.0):
    """A new page on the app, after the tuning panel has rendered (its summary shows a spectral radius)."""
    page = ctx.new_page()
    page.goto(url)
    page.get_by_text("spectral radius").first.wait_for(timeout=timeout_s * 1000)
    dismiss_notices(page)
    return page


def dismiss_notices(page) -> None:
    """Close viser's "Software WebGL rendering detected" notice if it is shown."""
    with contextlib.suppress(Exception):
        note = page.get_by_text("Software WebGL", exact=False)
        if note.count():
            page.locator(".mantine-Notification-closeButton").first.click(timeout=1000)


def wait_for(predicate, timeout_s: float = 10.0, interval: float = 0.05):
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"condition not met within {timeout_s} s")
        time.sleep(interval)
