"""A headless Chromium for the report: print the page to PDF, take a screenshot.

The browser is an external program, found on the PATH (``chromium``, ``chromium-headless-shell``,
``google-chrome`` …) or named by ``$LOADID_BROWSER``. It is run with its own command-line
printing (``--print-to-pdf``, ``--screenshot``) on a throw-away profile, so nothing but the
page's own file is read, and nothing is installed or fetched.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from ..errors import LoadidError, OutputError

__all__ = ["BROWSERS", "BrowserNotFound", "find_browser", "browser_command", "print_pdf",
           "screenshot", "INSTALL_HINT"]

#: Program names tried in order on the PATH.
BROWSERS = ("chromium", "chromium-headless-shell", "chromium-browser", "google-chrome",
            "google-chrome-stable", "chrome")
#: How to get one, in the error message of ``--pdf``.
INSTALL_HINT = ("install Chromium (Debian or Ubuntu: apt-get install chromium; macOS: brew "
                "install --cask chromium) or set LOADID_BROWSER to a Chrome or Chromium "
                "program")
#: Seconds a browser may take to print one report.
TIMEOUT_S = 180.0


class BrowserNotFound(LoadidError):
    """No headless browser is installed (exit code 2: the user can install one)."""


def find_browser() -> str:
    """The path of a Chrome or Chromium program.

    Raises
    ------
    BrowserNotFound
        When ``$LOADID_BROWSER`` names no program and none of :data:`BROWSERS` is on the PATH.
    """
    env = os.environ.get("LOADID_BROWSER")
    if env:
        found = shutil.which(env)
        if found is None:
            raise BrowserNotFound(f"LOADID_BROWSER={env}: no such program; {INSTALL_HINT}")
        return found
    for name in BROWSERS:
        found = shutil.which(name)
        if found is not None:
            return found
    raise BrowserNotFound(f"--pdf needs a headless browser and none was found; {INSTALL_HINT}")


def browser_command(browser: str, profile: Path) -> list[str]:
    """The browser with the options of an unattended headless run on a throw-away profile."""
    cmd = [browser, "--headless", "--disable-gpu", "--no-first-run", "--no-default-browser-check",
           "--disable-extensions", "--disable-background-networking", "--hide-scrollbars",
           f"--user-data-dir={profile}"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--no-sandbox")  # Chromium refuses to start its sandbox as root
    return cmd


def _run(args: list[str], browser: str, out: Path) -> None:
    with tempfile.TemporaryDirectory(prefix="loadid-browser-") as profile:
        cmd = browser_command(browser, Path(profile)) + args
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S,
                                  stdin=subprocess.DEVNULL, check=False)
        except (OSError, subprocess.TimeoutExpired) as err:
            raise OutputError(f"{out}: the browser {browser} failed ({err})") from err
    if proc.returncode != 0 or not out.is_file() or out.stat().st_size == 0:
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        why = lines[-1] if lines else f"exit code {proc.returncode}"
        raise OutputError(f"{out}: the browser {browser} wrote nothing ({why})")


def print_pdf(page: str | os.PathLike[str], pdf: str | os.PathLike[str],
              browser: str | None = None) -> None:
    """Print an HTML file to PDF with the page's own print CSS (``@page`` size and header).

    Raises
    ------
    BrowserNotFound
        When ``browser`` is None and none is installed.
    OutputError
        When the browser fails or writes no PDF.
    """
    browser = browser or find_browser()
    out = Path(pdf).resolve()
    _run(["--no-pdf-header-footer", f"--print-to-pdf={out}", Path(page).resolve().as_uri()],
         browser, out)
    if not out.read_bytes().startswith(b"%PDF"):
        raise OutputError(f"{out}: the browser {browser} wrote no PDF")


def screenshot(page: str | os.PathLike[str], png: str | os.PathLike[str], *,
               width: int = 1280, height: int = 2400, browser: str | None = None) -> None:
    """A PNG of the top of the page in a ``width`` × ``height`` window."""
    browser = browser or find_browser()
    out = Path(png).resolve()
    _run([f"--window-size={width},{height}", f"--screenshot={out}",
          Path(page).resolve().as_uri()], browser, out)
