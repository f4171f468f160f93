"""Headless Chromium for the report tests (Selenium, the system's chromium and chromedriver)
with the network off, and the few page reads the tests share.

Missing browser: the tests skip, saying how to install it; PHALANX_REQUIRE_BROWSER=1 (.ci/run)
makes that a failure, so CI never skips them.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

INSTALL = "install Chromium and its driver: sudo apt-get install chromium chromium-driver"


def binaries() -> tuple[str, str] | None:
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    return (browser, driver) if browser and driver else None


def require_browser() -> tuple[str, str]:
    found = binaries()
    if found is None:
        if os.environ.get("PHALANX_REQUIRE_BROWSER") == "1":
            pytest.fail(f"PHALANX_REQUIRE_BROWSER=1, but no chromium/chromedriver; {INSTALL}")
        pytest.skip(f"no chromium/chromedriver on PATH; {INSTALL}")
    return found


def start(width: int = 1400, height: int = 1000):
    """A headless Chromium that cannot reach any network (DNS mapped to nowhere, a proxy that
    does not exist, and the DevTools offline switch), logging the page's console."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    browser, driver_path = require_browser()
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for arg in (
        "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
        f"--window-size={width},{height}", "--host-resolver-rules=MAP * ~NOTFOUND",
        "--proxy-server=http://127.0.0.1:9", "--proxy-bypass-list=<-loopback>",
        "--allow-file-access-from-files", "--hide-scrollbars",
    ):  # fmt: skip
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    driver.execute_cdp_cmd("Network.enable", {})
    driver.execute_cdp_cmd(
        "Network.emulateNetworkConditions",
        {"offline": True, "latency": 0, "downloadThroughput": 0, "uploadThroughput": 0},
    )
    return driver


def load(driver, page: Path, timeout: float = 30.0) -> None:
    """Open `page` from a file:// URL and wait until every figure is drawn."""
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(page.resolve().as_uri())
    WebDriverWait(driver, timeout).until(
        lambda d: d.execute_script(
            "return typeof phalanxReady !== 'undefined' && document.querySelectorAll("
            "'.plot .main-svg').length >= Object.keys(PHALANX_FIGURES).length"
        )
    )
    driver.execute_async_script("const done = arguments[0]; phalanxReady.then(() => done(1));")


def severe(driver) -> list[str]:
    return [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def screenshot(driver, path: Path) -> Path:
    driver.save_screenshot(str(path))
    return path


def not_blank(path: Path) -> tuple[int, float]:
    """(distinct colours, standard deviation of the grey levels) of a screenshot."""
    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB"))
    colours = len(np.unique(img.reshape(-1, 3), axis=0))
    return colours, float(img.mean(axis=2).std())
