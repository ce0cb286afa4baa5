"""Headless Debian Chromium driven by Playwright (never ``playwright install``: no downloads here)."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator

from tests.helpers import NotWithinError, T, eventually, skip_unless

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def require_chromium() -> None:
    """Skip the calling test without Debian's Chromium (in CI: fail)."""
    skip_unless(os.path.exists(CHROMIUM), "Debian chromium is not installed")


@contextlib.contextmanager
def chromium_page(url: str, width: int = 1500, height: int = 950) -> Iterator:
    """A Playwright page in a fresh headless Chromium profile, at ``url`` (skips or fails without Chromium)."""
    require_chromium()
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="era-chromium-")
    try:
        with sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                profile,
                executable_path=CHROMIUM,
                args=CHROMIUM_ARGS,
                headless=True,
                viewport={"width": width, "height": height},
            )
            try:
                page = context.pages[0] if context.pages else context.new_page()
                page.goto(url, wait_until="domcontentloaded", timeout=60_000)
                yield page
            finally:
                context.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def slider(page, label: str):
    """The ``[role=slider]`` of the viser slider whose label reads ``label``."""
    label_el = page.locator("label", has_text=label).first
    for_id = label_el.get_attribute("for")
    return page.locator(f"[id='{for_id}'] [role=slider]")


#: A page function (arg: [camera names, width, height]): true once every camera pane of the page
#: script (console/static/frames_worker.js draws them) holds a frame of that size, not all black.
PANES_DRAWN = """async ([names, w, h]) => {
    if (!window.eraConsole || !window.eraConsole.worker) return false;
    const px = await window.eraConsole.ask("pixels");
    const ok = (p) => p && p.seq !== null && p.width === w && p.height === h && p.light > 30;
    return names.every((n) => ok(px[n]));
}"""


def until_it_takes(
    act: Callable[[], None], took: Callable[[], T], what: str, attempts: int = 3, each_s: float = 10.0
) -> T:
    """Do ``act`` (a click, a typed value) until ``took()`` is truthy within ``each_s``; return that value.

    A page busy drawing its 3D view in software WebGL can drop a click on a panel it is still
    showing, or apply it seconds late. Only for acts that are harmless to repeat (a tab, a field's
    value, an idempotent button) or whose first effect ``took`` sees at once (an answer to a command).
    Fails after ``attempts`` tries, naming ``what`` was awaited.
    """
    for _attempt in range(attempts):
        act()
        try:
            return eventually(took, each_s, what)
        except NotWithinError:
            continue
    raise AssertionError(f"{what}: tried {attempts} times, {each_s} s each, it never took")


def show_tab(page, name: str) -> None:
    """Open the console's tab ``name`` (Operate, Joints, Link, Events, Authority)."""
    tab = page.get_by_role("tab", name=name)
    selected = page.get_by_role("tab", name=name, selected=True)
    # A page just opened on a loaded machine builds its panels seconds after the DOM: wait for the tab first
    # (a click's own 30 s timeout would spend the attempts).
    tab.first.wait_for(state="attached", timeout=90_000)
    until_it_takes(lambda: tab.click(force=True), lambda: selected.count() > 0, f"the {name} tab shown")


def wait_enabled(page, name: str, timeout_ms: int = 60_000) -> None:
    """Wait until a button whose text holds ``name`` is enabled in the page (its state reached the DOM)."""
    page.wait_for_function(
        f"() => [...document.querySelectorAll('button')].some(b => b.textContent.includes({name!r}) && !b.disabled)",
        timeout=timeout_ms,
    )


def click(page, name: str) -> None:
    """Click the button ``name``. ``force``: skip Playwright's wait for a layout stable over two animation
    frames (seconds on software WebGL); the click itself is a real one."""
    page.get_by_role("button", name=name, exact=True).click(force=True)


def click_until(page, name: str, done) -> None:
    """Click the button ``name`` until ``done()``: again only while nothing took (a dropped click)."""
    until_it_takes(lambda: click(page, name), done, f"what {name!r} does")
