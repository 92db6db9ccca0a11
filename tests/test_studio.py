"""The studio in a real browser: headless Chromium (Debian's chromium and chromium-driver, installed
by `make install`) driven by Selenium, against a `throwing serve` that this test starts.

It draws a box with the mouse, presses Plan, checks that the landing the page shows is the API's
answer to the same request, and saves a screenshot to out/studio/studio.png. Skipped, with the
reason, only where Chromium or its driver is missing.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import urllib.request
from pathlib import Path

import pytest

selenium = pytest.importorskip("selenium", reason="the package selenium is not installed")
pytest.importorskip("fastapi", reason="the optional package fastapi is not installed")

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
DRIVER = shutil.which("chromedriver") or ("/usr/bin/chromedriver" if os.path.exists("/usr/bin/chromedriver") else None)
pytestmark = pytest.mark.skipif(CHROMIUM is None or DRIVER is None,
                                reason="Chromium or chromedriver is not installed (make install: apt-get install "
                                       "chromium chromium-driver)")
SHOT = Path(__file__).resolve().parents[1] / "out" / "studio" / "studio.png"


@pytest.fixture(scope="module")
def server():
    from app.load import Server

    with Server() as srv:  # `throwing serve` on a free loopback port, answering /health
        yield f"http://127.0.0.1:{srv.port}"


@pytest.fixture(scope="module")
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,1000"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(DRIVER), options=opts)
    yield driver
    driver.quit()


def _api(url, path, body):
    req = urllib.request.Request(url + path, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=120) as r:
        return json.loads(r.read())


def _drag(browser, canvas, a, b):
    """Drag on the canvas from world point a to world point b (x, z) [m]."""
    from selenium.webdriver.common.action_chains import ActionChains

    to_px = browser.execute_script(
        "const r = arguments[0].getBoundingClientRect();"
        "return [r.width / arguments[0].width, r.height / arguments[0].height, r.width, r.height];", canvas)
    sx, sz, w, h = to_px
    pix = lambda p: (int((p[0] + 0.6) * 375 * sx - w / 2), int((1.66 - p[1]) * 375 * sz - h / 2))
    (ax, az), (bx, bz) = pix(a), pix(b)
    ActionChains(browser).move_to_element_with_offset(canvas, ax, az).click_and_hold() \
        .move_by_offset((bx - ax) // 2, (bz - az) // 2).move_by_offset(bx - ax - (bx - ax) // 2, bz - az - (bz - az) // 2) \
        .release().perform()


def test_draw_a_box_plan_and_the_page_shows_the_apis_landing(server, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    browser.get(server + "/")
    WebDriverWait(browser, 60).until(lambda d: d.execute_script("return document.body.dataset.ready === '1'"))
    # the page fits a 1400-pixel window: no horizontal scrollbar, the side panel's list inside it
    fit = browser.execute_script(
        "const e = document.documentElement; const b = document.getElementById('builtin').getBoundingClientRect();"
        "return [e.scrollWidth, e.clientWidth, b.right];")
    assert fit[0] <= fit[1] and fit[2] <= fit[1], fit
    target = browser.find_element(By.ID, "target")
    target.clear()
    target.send_keys("1.1")
    canvas = browser.find_element(By.ID, "room")
    _drag(browser, canvas, (0.55, 0.0), (0.68, 0.32))
    boxes = browser.execute_script("return window.studio.boxes")
    assert len(boxes) == 1, boxes
    b = boxes[0]
    assert b["x0"] == pytest.approx(0.55, abs=0.02) and b["x1"] == pytest.approx(0.68, abs=0.02)
    assert b["z0"] == pytest.approx(0.0, abs=0.02) and b["z1"] == pytest.approx(0.32, abs=0.02)
    browser.find_element(By.ID, "plan").click()
    WebDriverWait(browser, 120).until(
        lambda d: d.find_element(By.ID, "status").get_attribute("data-state") in ("done", "unsolved", "error"))
    status = browser.find_element(By.ID, "status")
    assert status.get_attribute("data-state") in ("done", "unsolved"), status.text
    sent = browser.execute_script("return window.lastRequest")
    assert sent["situation"]["box"][0]["x"] == [b["x0"], b["x1"]] and sent["target"] == 1.1
    shown = browser.find_element(By.ID, "landing")
    api = _api(server, "/plan", sent)
    assert float(shown.get_attribute("data-value")) == api["landing_x"]
    assert shown.text == f"{api['landing_x']:.4f}"
    assert browser.find_element(By.ID, "solved").text == ("yes" if api["solved"] else "no")
    time.sleep(1.5)  # the animation plays the throw to its end
    SHOT.parent.mkdir(parents=True, exist_ok=True)
    browser.save_screenshot(str(SHOT))
    assert SHOT.stat().st_size > 10_000


def test_bad_situation_is_shown_not_crashed(server, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    browser.get(server + "/")
    WebDriverWait(browser, 60).until(lambda d: d.execute_script("return document.body.dataset.ready === '1'"))
    browser.find_element(By.ID, "use-ceiling").click()
    ceiling = browser.find_element(By.ID, "ceiling_z")
    ceiling.clear()
    ceiling.send_keys("0.5")  # below the shoulder: the service refuses it, naming the field
    browser.find_element(By.ID, "plan").click()
    WebDriverWait(browser, 60).until(lambda d: d.find_element(By.ID, "status").get_attribute("data-state") == "error")
    assert "situation" in browser.find_element(By.ID, "status").text


def test_builtins_load_into_the_form(server, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select, WebDriverWait

    browser.get(server + "/")
    WebDriverWait(browser, 60).until(lambda d: d.execute_script("return document.body.dataset.ready === '1'"))
    sits = _api_get(server, "/situations")
    with_box = next(s for s in sits if s["situation"].get("box"))
    Select(browser.find_element(By.ID, "builtin")).select_by_value(with_box["name"])
    boxes = browser.execute_script("return window.studio.boxes")
    assert len(boxes) == len(with_box["situation"]["box"])
    assert browser.execute_script("return situationBody().box") == with_box["situation"]["box"]
    # the search fields' help and choices come from the request declaration (via /openapi.json)
    from search.requests import SearchRequest

    params = SearchRequest.params()
    assert browser.find_element(By.ID, "seed").get_attribute("title") == params["seed"][0].doc
    options = [o.text for o in Select(browser.find_element(By.ID, "method")).options]
    assert tuple(options) == params["method"][0].choices


def _api_get(url, path):
    with urllib.request.urlopen(url + path, timeout=60) as r:
        return json.loads(r.read())
