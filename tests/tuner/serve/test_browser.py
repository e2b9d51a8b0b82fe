"""The service's page in headless Chromium (Debian's chromium and chromium-driver, driven by selenium).

- a design on the paper rig submitted through the page's form, followed to its end on the job page,
  which shows its results as a table, the step-response plot and the gain file's download link; the
  gain file is the one `tune design` writes with the same seed; its sweep links back to it;
- two and four designs compared at 1280 px: metrics side by side, every step response on one plot, nothing
  off-screen;
- the stored script of issue 22 (a rig named with a script, an identified rig file served back) does
  not run, on the job page or opened directly;
- a page on another origin that posts a job with a no-cors multipart fetch is refused (403) and
  queues nothing;
- a failed job shows its stderr.

Set QUADTUNE_SCREENSHOT=DIR to keep screenshots of the job page and the compare view (the README's
is docs/serve-page.png).
"""

from __future__ import annotations

import functools
import http.server
import json
import math
import os
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from serving import free_port, serving, wait_for

from support import REPO

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason="chromium and chromium-driver not installed (apt-get install chromium chromium-driver)",
)
PAYLOAD = '<img src=x onerror="document.title=\'xss\'"><script>document.title="xss"</script>'


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with serving(tmp_path_factory.mktemp("serve"), workers=2) as url:
        yield url


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[Any]:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=1280,1400",
                 f"--user-data-dir={tmp_path / 'chromium-profile'}"):  # fmt: skip
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"performance": "ALL", "browser": "ALL"})
    prefs = {"download.default_directory": str(tmp_path / "downloads"), "download.prompt_for_download": False}
    options.add_experimental_option("prefs", prefs)
    driver = webdriver.Chrome(options=options, service=Service(executable_path=str(DRIVER)))
    yield driver
    driver.quit()


def ended(driver: Any) -> None:
    """Wait until the job page shows a final state (the page redraws its pane each second while the job runs)."""
    from selenium.common.exceptions import StaleElementReferenceException
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, 600, poll_frequency=1, ignored_exceptions=(StaleElementReferenceException,)).until(
        lambda d: d.find_element(By.ID, "state").text in ("done", "fails the spec", "failed", "cancelled")
    )


def shot(driver: Any, name: str) -> None:
    if os.environ.get("QUADTUNE_SCREENSHOT"):
        driver.save_screenshot(str(Path(os.environ["QUADTUNE_SCREENSHOT"]) / name))


def _form(options: dict[str, Any], *files: tuple[str, str, bytes]) -> list[tuple[str, Any]]:
    return [("options", (None, json.dumps(options))), *((f, (n, b)) for f, n, b in files)]


def test_a_design_submitted_on_the_page_shows_its_results_plot_and_gain_file(server: str, browser: Any, tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import Select, WebDriverWait

    # the same design run directly, meanwhile: the service must give the same gains
    direct = subprocess.Popen([sys.executable, "-m", "tuner", "design", "--axis", "pitch", "--controller", "lqr",
                               "--out", str(tmp_path / "direct")], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    driver = browser
    driver.get(server + "/")
    wait = WebDriverWait(driver, 30)
    form = wait.until(ec.presence_of_element_located((By.ID, "design-form")))
    Select(form.find_element(By.NAME, "axis")).select_by_visible_text("pitch")
    Select(form.find_element(By.NAME, "controller")).select_by_visible_text("lqr")
    form.find_element(By.ID, "submit-design").click()
    wait.until(lambda d: "#/job/" in d.current_url)
    job_id = driver.current_url.rsplit("/", 1)[-1]
    from selenium.common.exceptions import NoSuchElementException, StaleElementReferenceException

    stage = WebDriverWait(driver, 120, ignored_exceptions=(NoSuchElementException, StaleElementReferenceException)).until(
        lambda d: d.find_element(By.CSS_SELECTOR, "#stage b").text
    )
    print(f"stage shown: {stage}")  # queued: "waiting for a worker"; running: the command's own progress line
    ended(driver)
    code = direct.wait(timeout=600)
    assert code in (0, 1), direct.stderr.read() if direct.stderr else ""
    made = json.loads((tmp_path / "direct" / "pitch-lqr.json").read_text())
    assert driver.find_element(By.ID, "state").text == ("done" if code == 0 else "fails the spec")
    row = wait.until(ec.presence_of_element_located((By.CSS_SELECTOR, "table.design tr[data-file='pitch-lqr.json']")))
    verdict = row.find_elements(By.TAG_NAME, "td")[1]
    assert verdict.text == ("PASS" if made["predicted"]["pass"] else "FAIL")
    assert verdict.get_attribute("class") == ("pass" if made["predicted"]["pass"] else "fail")
    assert made["predicted"]["binding"]["requirement"] in row.text
    plot = wait.until(ec.presence_of_element_located((By.CSS_SELECTOR, "img[alt='pitch.png']")))
    wait.until(lambda d: d.execute_script("return arguments[0].complete && arguments[0].naturalWidth", plot) > 0)
    link = driver.find_element(By.LINK_TEXT, "pitch-lqr.json")
    assert link.get_attribute("download") == "pitch-lqr.json"
    shot(driver, "job.png")
    served = httpx.get(server + link.get_attribute("data-url"), timeout=30).json()
    assert served["schema"] == "quadtune.gains/1" and (served["axis"], served["controller"]) == ("pitch", "lqr")
    assert httpx.get(f"{server}/api/jobs/{job_id}").json()["exit_code"] == code  # the command's own exit code
    assert served["gains"] == made["gains"] and served["digest"] == made["digest"]  # same seed, same gains, same judgement

    driver.find_element(By.XPATH, "//button[starts-with(., 'Sweep the recommended designs')]").click()
    wait.until(lambda d: "#/job/" in d.current_url and not d.current_url.endswith(job_id))
    ended(driver)
    table = wait.until(ec.presence_of_element_located((By.CSS_SELECTOR, "table.yield")))
    assert "pitch-lqr.json" in table.text and "%" in table.text
    assert driver.find_elements(By.CSS_SELECTOR, "img[alt^='histograms-']")
    assert driver.find_element(By.CSS_SELECTOR, "#lineage a").text == job_id  # sweep -> the design it came from
    sweep_id = driver.current_url.rsplit("/", 1)[-1]
    driver.get(f"{server}/#/job/{job_id}")
    children = WebDriverWait(driver, 30).until(ec.presence_of_element_located((By.CSS_SELECTOR, "#children a")))
    assert children.text == sweep_id  # design -> its sweeps

    driver.get(f"{server}/#/")
    row = WebDriverWait(driver, 30).until(ec.presence_of_element_located((By.CSS_SELECTOR, f"tr[data-job='{job_id}']")))
    assert "--axis pitch" in row.text


def test_two_to_four_designs_compared_fit_1280_px_with_one_overlaid_plot(server: str, browser: Any) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    http = httpx.Client(base_url=server, timeout=60.0)
    controllers = ("lqr", "lqr-ff", "pid", "2dof")
    ids = [http.post("/api/jobs/design", files=_form({"axis": "pitch", "controller": c})).json()["job"]["id"]
           for c in controllers]  # fmt: skip
    jobs = [wait_for(http, i, timeout=1800) for i in ids]
    assert [j["state"] for j in jobs] == ["done"] * 4, jobs
    driver = browser
    assert driver.execute_script("return window.innerWidth") <= 1280
    for n in (2, 4):
        driver.get(f"{server}/#/compare/{'/'.join(ids[:n])}")
        WebDriverWait(driver, 60).until(lambda d, n=n: len(d.find_elements(By.CSS_SELECTOR, "svg.overlay polyline.step")) == n)
        assert len(driver.find_elements(By.CSS_SELECTOR, "svg.overlay")) == 1  # one plot, every response on it
        assert driver.find_elements(By.CSS_SELECTOR, ".plots img") == []  # not pages of PNGs
        fits(driver, "table.compare", "svg.overlay")
        header = driver.find_elements(By.CSS_SELECTOR, "table.compare tr:first-child th")
        assert [h.text.split(" (")[0] for h in header[1:]] == [f"pitch-{c}.json" for c in controllers[:n]]
        verdicts = driver.find_elements(By.CSS_SELECTOR, "table.compare tr:nth-child(2) td")
        assert [v.get_attribute("class") for v in verdicts] == [
            "pass" if j["results"]["designs"][0]["pass"] else "fail" for j in jobs[:n]
        ]
        shot(driver, f"compare-{n}.png")
    # each overlaid line is the design's nominal step response: it ends at the reference (zero steady-state error)
    for j in jobs:
        step = j["results"]["designs"][0]["step"]
        assert abs(step["y"][-1] - step["reference"]) < 0.05 * step["reference"]
    driver.get(f"{server}/#/job/{ids[3]}")  # the single design's page: its table whole, gains included
    WebDriverWait(driver, 60).until(lambda d: d.find_elements(By.CSS_SELECTOR, "table.design tr[data-gains] td.gains"))
    fits(driver, "table.design", "tr[data-gains] td.gains")
    gains = driver.find_element(By.CSS_SELECTOR, "tr[data-gains] td.gains").text
    assert gains.startswith("gains: ") and all(k in gains for k in jobs[3]["results"]["designs"][0]["gains"]), gains
    assert "[object" not in gains, gains  # a 2dof's nested model is written out, not as JS's name for an object


def fits(driver: Any, *selectors: str) -> None:
    """Nothing on the page is wider than the window, and no element of ``selectors`` (nor any cell of a table) is cut off
    by its scrolling box or the window's edge."""
    width = driver.execute_script("return window.innerWidth")
    assert driver.execute_script("return document.documentElement.scrollWidth") <= width
    for selector in selectors:
        right = driver.execute_script(f"return document.querySelector('{selector}').getBoundingClientRect().right")
        assert right <= width, (selector, right)
    clipped = driver.execute_script(
        "return [...document.querySelectorAll('.scroll')].filter((b) => b.scrollWidth > b.clientWidth + 1).length"
    )
    assert clipped == 0, "a table wider than its box (its last columns scrolled out of sight)"


def _run_log(path: Path) -> bytes:
    """A noise-free pitch run log of the paper's identified model (Eq. 15 after Eq. 22), written by the runtime's RunLog."""
    import control

    from plant import excitation
    from runtime.runlog import COLUMNS, RunLog, TickRecord

    ts = 0.01
    t, u = excitation.prbs(30.0, ts, 2.0, seed=7, min_hold=0.1)
    plant = control.c2d(control.tf([0.03], [0.1, 1.0]) * control.tf([60.0], [1.0, 3.3, 13.6]), ts, "zoh")
    y = np.asarray(control.forced_response(plant, t, np.r_[0.0, u[:-1]]).outputs, dtype=float)
    blank: dict[str, Any] = {c: math.nan for c in COLUMNS} | {"fault": ""}
    log = RunLog(path)
    for k, (tk, uk, yk) in enumerate(zip(t, u, y, strict=True)):
        log.write(TickRecord(**blank | {"tick": k, "t": tk, "phase": "run", "u_pitch": uk, "pitch": yk}))
    log.close()
    return path.read_bytes()


def test_the_stored_script_of_the_trial_does_not_run(server: str, browser: Any, tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    http = httpx.Client(base_url=server, timeout=60.0)
    rig = (REPO / "plant" / "rigs" / "paper.toml").read_text().replace('name = "paper"', f"name = {json.dumps(PAYLOAD)}", 1)
    log = _run_log(tmp_path / "run.csv")
    files = (("rig", "lab.toml", rig.encode()), ("log", "run.csv", log))
    refused = http.post("/api/jobs/identify", files=_form({"axis": "pitch", "write": "report.html"}, *files))
    assert refused.status_code == 422  # the trial's own request: --write is a rig file
    reply = http.post("/api/jobs/identify", files=_form({"axis": "pitch", "write": "identified.toml"}, *files))
    assert reply.status_code == 201, reply.text
    job = wait_for(http, reply.json()["job"]["id"])
    assert job["state"] == "done", (job, http.get(f"/api/jobs/{job['id']}/log/stderr").text)
    url = f"{server}/api/jobs/{job['id']}/artifacts/identified.toml"
    stored = httpx.get(url).content
    assert b"<img src=x onerror=" in stored and b"<script>" in stored  # stored: what matters is how it is served

    driver = browser
    driver.get(server + "/")
    title = driver.title
    driver.get(f"{server}/#/job/{job['id']}")
    WebDriverWait(driver, 60).until(lambda d: d.find_elements(By.ID, "files"))
    driver.get(url)  # opened directly, as a link in a mail would: an attachment, never a page of the service's origin
    driver.get(server + "/")
    assert driver.title == title != "xss"
    assert driver.execute_script("return document.querySelectorAll('img[src=x]').length") == 0
    served = httpx.get(url)
    assert served.headers["content-disposition"].startswith("attachment")
    assert served.headers["content-type"].startswith("text/plain")
    assert served.headers["x-content-type-options"] == "nosniff" and "sandbox" in served.headers["content-security-policy"]
    # the page's own CSP would stop an injected inline script too: only its own script runs
    assert "script-src 'self'" in httpx.get(server + "/").headers["content-security-policy"]


def test_a_write_from_another_origins_page_is_refused(server: str, browser: Any, tmp_path: Path) -> None:
    site = tmp_path / "evil"
    site.mkdir()
    (site / "index.html").write_text(f"""<!doctype html><title>evil</title><script>
const f = new FormData();
f.append("options", JSON.stringify({{axis: "pitch", duration: 1, seed: 4242}}));
fetch("{server}/api/jobs/excite", {{method: "POST", mode: "no-cors", body: f}})
  .then(() => {{ document.title = "sent"; }}, (e) => {{ document.title = "error " + e; }});
</script>""")
    port = free_port()
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(site))
    evil = http.server.ThreadingHTTPServer(("127.0.0.1", port), handler)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        from selenium.webdriver.support.ui import WebDriverWait

        browser.get(f"http://127.0.0.1:{port}/index.html")
        WebDriverWait(browser, 30).until(lambda d: d.title != "evil")
        # an opaque answer, or none to the page at all: the service's Cross-Origin-Resource-Policy withholds it
        assert browser.title in ("sent", "error TypeError: Failed to fetch"), browser.title
        sent: set[str] = set()
        statuses: list[int] = []
        messages = [json.loads(entry["message"])["message"] for entry in browser.get_log("performance")]
        for m in messages:
            if m["method"] == "Network.requestWillBeSent" and m["params"]["request"]["url"].endswith("/api/jobs/excite"):
                sent.add(m["params"]["requestId"])
        for m in messages:  # the status the service answered, as the network stack saw it (blocked or not)
            if m["method"] == "Network.responseReceivedExtraInfo" and m["params"]["requestId"] in sent:
                statuses.append(m["params"]["statusCode"])
        assert sent and statuses == [403], (sent, statuses)
    finally:
        evil.shutdown()
    jobs = httpx.get(f"{server}/api/jobs?limit=1000").json()
    assert not any(j["options"].get("seed") == 4242 for j in jobs)


def test_a_failed_job_shows_its_stderr(server: str, browser: Any) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    http = httpx.Client(base_url=server, timeout=60.0)
    reply = http.post("/api/jobs/design", files=_form({"axis": "pitch", "settling": 0.05}))  # below the minimum-time bound
    job = wait_for(http, reply.json()["job"]["id"])
    assert job["state"] == "failed" and job["exit_code"] == 2
    browser.get(f"{server}/#/job/{job['id']}")
    ended(browser)
    stderr = WebDriverWait(browser, 30).until(lambda d: d.find_element(By.ID, "stderr"))
    assert job["error"] in stderr.text and browser.find_element(By.ID, "state").get_attribute("class") == "state-failed"


def _refused(driver: Any) -> str:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    return str(WebDriverWait(driver, 60).until(lambda d: d.find_element(By.ID, "refused")).text)


def test_an_unknown_job_id_says_so(server: str, browser: Any) -> None:
    browser.get(f"{server}/#/job/20261224-000000-deadbeef")
    assert _refused(browser) == "no job '20261224-000000-deadbeef'"


def test_designs_whose_steps_are_in_different_units_are_not_plotted_on_one_axis(server: str, browser: Any) -> None:
    http = httpx.Client(base_url=server, timeout=60.0)
    ids = [http.post("/api/jobs/design", files=_form(o)).json()["job"]["id"]
           for o in ({"axis": "pitch", "controller": "lqr"}, {"axis": "yaw", "controller": "pi"})]  # fmt: skip
    jobs = [wait_for(http, i, timeout=1800) for i in ids]
    assert [j["state"] for j in jobs] == ["done"] * 2, jobs
    units = [j["results"]["designs"][0]["step"]["unit"] for j in jobs]
    assert units[0] != units[1], units  # an angle and a rate
    browser.get(f"{server}/#/compare/{'/'.join(ids)}")
    assert _refused(browser) == (f"these designs' step responses are in {units[0]} and {units[1]}: compare designs whose "
                                 "responses share a unit")  # fmt: skip
    assert browser.find_elements("css selector", "svg.overlay") == []


def test_a_wrong_token_shows_the_services_message(tmp_path: Path, browser: Any) -> None:
    import signal

    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from serving import start_server

    port = free_port()
    proc = start_server(tmp_path / "store", port, "--workers", "1", "--token", "a-token-of-16-chars", log=tmp_path / "log")
    try:
        browser.get(f"http://127.0.0.1:{port}/")
        browser.find_element(By.ID, "token").send_keys("not-the-token-at-all", Keys.TAB)
        assert _refused(browser) == "this needs 'Authorization: Bearer <token>' (tune serve --token)"
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
