"""The service's page in headless Chromium (Debian's chromium and chromium-driver, driven by selenium).

A design on the paper rig submitted through the page's form, followed to its end on the job page,
which shows the step-response plot and the gain file's download link; the gain file is the one
`tune design` writes with the same seed. Set QUADTUNE_SCREENSHOT=PATH to keep a screenshot of the
job page (the README's is docs/serve-page.png).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from serving import serving

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason="chromium and chromium-driver not installed (apt-get install chromium chromium-driver)",
)


@pytest.fixture
def server(tmp_path: Path) -> Iterator[str]:
    with serving(tmp_path, workers=1) as url:
        yield url


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[object]:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=1280,1400",
                 f"--user-data-dir={tmp_path / 'chromium-profile'}"):  # fmt: skip
        options.add_argument(flag)
    driver = webdriver.Chrome(options=options, service=Service(executable_path=str(DRIVER)))
    yield driver
    driver.quit()


def ended(driver: object) -> None:
    """Wait until the job page shows a final state (the page redraws its pane each second while the job runs)."""
    from selenium.common.exceptions import StaleElementReferenceException
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, 300, poll_frequency=1, ignored_exceptions=(StaleElementReferenceException,)).until(
        lambda d: d.find_element(By.ID, "state").text in ("done", "failed", "cancelled")
    )


def test_a_design_submitted_on_the_page_shows_its_plot_and_gain_file(server: str, browser: object, tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import Select, WebDriverWait

    # the same design run directly, meanwhile: the service must give the same gains
    direct = subprocess.Popen([sys.executable, "-m", "tuner", "design", "--axis", "pitch", "--controller", "lqr",
                               "--out", str(tmp_path / "direct")], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    driver = browser
    driver.get(server + "/")  # type: ignore[attr-defined]
    wait = WebDriverWait(driver, 30)
    form = wait.until(ec.presence_of_element_located((By.ID, "design-form")))
    Select(form.find_element(By.NAME, "axis")).select_by_visible_text("pitch")
    Select(form.find_element(By.NAME, "controller")).select_by_visible_text("lqr")
    form.find_element(By.ID, "submit-design").click()
    wait.until(lambda d: "#/job/" in d.current_url)
    job_id = driver.current_url.rsplit("/", 1)[-1]  # type: ignore[attr-defined]
    ended(driver)
    assert driver.find_element(By.ID, "state").text == "done"  # type: ignore[attr-defined]
    plot = wait.until(ec.presence_of_element_located((By.CSS_SELECTOR, "img[alt='pitch.png']")))
    wait.until(lambda d: d.execute_script("return arguments[0].complete && arguments[0].naturalWidth", plot) > 0)
    link = driver.find_element(By.LINK_TEXT, "pitch-lqr.json")  # type: ignore[attr-defined]
    assert link.get_attribute("download") == "pitch-lqr.json"
    if os.environ.get("QUADTUNE_SCREENSHOT"):
        driver.save_screenshot(os.environ["QUADTUNE_SCREENSHOT"])  # type: ignore[attr-defined]

    href = link.get_attribute("href")

    driver.find_element(By.XPATH, "//button[starts-with(., 'Sweep the recommended designs')]").click()  # type: ignore[attr-defined]
    wait.until(lambda d: "#/job/" in d.current_url and not d.current_url.endswith(job_id))
    ended(driver)
    assert driver.find_element(By.ID, "state").text == "done"  # type: ignore[attr-defined]
    table = wait.until(ec.presence_of_element_located((By.CSS_SELECTOR, "table.yield")))
    assert "pitch-lqr.json" in table.text and "%" in table.text
    assert driver.find_elements(By.CSS_SELECTOR, "img[alt^='histograms-']")  # type: ignore[attr-defined]

    driver.get(f"{server}/#/")  # type: ignore[attr-defined]
    row = WebDriverWait(driver, 30).until(ec.presence_of_element_located((By.CSS_SELECTOR, f"tr[data-job='{job_id}']")))
    assert "done" in row.text and "--axis pitch" in row.text
    driver.get(f"{server}/#/compare/{job_id}/{job_id}")  # type: ignore[attr-defined]
    WebDriverWait(driver, 30).until(lambda d: len(d.find_elements(By.CSS_SELECTOR, ".side img[alt='pitch.png']")) == 2)

    served = json.loads(httpx.get(href, timeout=30).content)
    assert served["schema"] == "quadtune.gains/1" and (served["axis"], served["controller"]) == ("pitch", "lqr")
    # the same exit code as the command's own (0 on the paper spec since the search sees its margin floors; 1 for a
    # design that fails, as `tune design` says), and the same files
    code = direct.wait(timeout=300)
    assert code in (0, 1), direct.stderr.read() if direct.stderr else ""
    assert httpx.get(f"{server}/api/jobs/{job_id}").json()["exit_code"] == code
    made = json.loads((tmp_path / "direct" / "pitch-lqr.json").read_text())
    assert served["gains"] == made["gains"] and served["digest"] == made["digest"]  # same seed, same gains, same judgement
