"""Headless Debian Chromium driven by selenium (chromium-driver), with the outside network cut.

No browser is downloaded: the binary and the driver are the Debian packages'. Every host but the
loopback resolves to nothing and every other request goes to a proxy that is not there, so a page
that needed the internet fails loudly.
"""
from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

CHROMIUM = os.environ.get("LOCOMOTION_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("LOCOMOTION_CHROMEDRIVER", "/usr/bin/chromedriver")
OFFLINE_FLAGS = ("--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
                 "--proxy-server=http://127.0.0.1:9")  # loopback bypasses the proxy; nothing listens on :9


def missing_browser() -> str | None:
    """Why the browser tests cannot run here, or None."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install selenium)"
    for path in (CHROMIUM, CHROMEDRIVER):
        if not (Path(path).is_file() or shutil.which(path)):
            return f"{path} is not installed (apt-get install chromium chromium-driver)"
    return None


def require_browser() -> bool:
    return os.environ.get("LOCOMOTION_REQUIRE_BROWSER", "").lower() not in ("", "0", "false", "no")


def start_chromium(profile_dir: Path, width: int = 1400, height: int = 1000, offline: bool = True):
    """A selenium Chrome driver on Debian's chromium, headless, with a fresh profile and its console log."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-default-apps",
                 "--use-angle=swiftshader", "--enable-unsafe-swiftshader", f"--window-size={width},{height}",
                 f"--user-data-dir={profile_dir}", *(OFFLINE_FLAGS if offline else ())):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    os.environ.setdefault("SE_OFFLINE", "true")  # selenium manager must not look for drivers online
    return webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=options)


def wait_for(driver, script: str, timeout: float = 30.0, interval: float = 0.05):
    """Poll a JS expression (`return ...`) until it is truthy; returns its value."""
    deadline = time.monotonic() + timeout
    value = None
    while time.monotonic() < deadline:
        value = driver.execute_script(script)
        if value:
            return value
        time.sleep(interval)
    errors = driver.execute_script("return window.preview ? window.preview.state.errors : null")
    raise AssertionError(f"timed out after {timeout} s waiting for: {script} (last value {value!r}; page errors "
                         f"{errors!r})")


def console_errors(driver) -> list[str]:
    """The SEVERE entries of the browser console since the last call."""
    return [entry["message"] for entry in driver.get_log("browser") if entry.get("level") == "SEVERE"]
