"""The report in headless Chromium (Selenium): the table, the outcome filter, an episode's map and
frames, paging, and on-demand details through ``--serve``. Saves screenshots as test artifacts
(under pytest's tmp dir, and under ``$LINGONAV_ARTIFACTS`` when set).

Needs Debian's ``chromium`` and ``chromium-driver`` and the ``selenium`` package; skips otherwise.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import threading
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
if CHROMIUM is None or CHROMEDRIVER is None:
    pytest.skip("chromium and chromedriver are not installed (apt-get install chromium chromium-driver)", allow_module_level=True)
webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install selenium)")

from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support.ui import Select, WebDriverWait  # noqa: E402

from lingonav.datasets.generate import DatasetSpec, generate_dataset  # noqa: E402
from lingonav.evaluation.evaluate_cli import run_evaluation  # noqa: E402
from lingonav.report import FrameOptions, ReportOptions, build_report  # noqa: E402

FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--window-size=1500,1300",
)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """RoomNav with both outcomes: the expert finished the first episodes, the random agent resumed the log."""
    root = tmp_path_factory.mktemp("browser")
    data = root / "data"
    generate_dataset(DatasetSpec(tasks=("roomnav",), houses=4, episodes=4, seed=1, rooms=(4, 6)), data)
    expert3 = root / "roomnav_expert3"
    run_evaluation(str(data), "roomnav", "expert", "train", str(expert3), limit=3, quiet=True)
    # `lingonav evaluate` refuses to resume another agent's run directory; the runner API resumes any log,
    # which gives the report a run with mixed outcomes (the expert's first episodes, then random's).
    from lingonav.agents.baselines import make_agent
    from lingonav.datasets.generate import Dataset
    from lingonav.evaluation.runner import evaluate, write_outputs

    run = root / "roomnav_mixed"
    run.mkdir()
    (run / "trajectories.jsonl").write_bytes((expert3 / "trajectories.jsonl").read_bytes())
    ds = Dataset(data)
    eps = ds.episodes("roomnav", "train")
    res = evaluate(make_agent("random"), "roomnav", eps, ds.scenes_for(eps), log_path=run / "trajectories.jsonl")
    write_outputs(res, run, {"data": str(data), "task": "roomnav", "agent": "random", "split": "train",
                             "episodes": len(eps), "seed": 0, "resumed_from": res.skipped})
    return run


@pytest.fixture(scope="module")
def driver():
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in FLAGS:
        opts.add_argument(flag)
    profile = tempfile.mkdtemp(prefix="lingonav-chromium-")
    opts.add_argument(f"--user-data-dir={profile}")
    d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    d.set_page_load_timeout(30)
    yield d
    d.quit()
    shutil.rmtree(profile, ignore_errors=True)


def _artifact(driver, tmp_path: Path, name: str) -> Path:
    p = tmp_path / name
    assert driver.save_screenshot(str(p)) and p.stat().st_size > 10_000
    target = os.environ.get("LINGONAV_ARTIFACTS")
    if target:
        Path(target).mkdir(parents=True, exist_ok=True)
        shutil.copy(p, Path(target) / name)
    return p


def _records(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "trajectories.jsonl").read_text().splitlines() if line.strip()]


def _rows(driver):
    return driver.find_elements(By.CSS_SELECTOR, "#episode-table tbody tr")


def _open(driver, url: str) -> None:
    driver.get(url)
    WebDriverWait(driver, 20).until(lambda d: d.find_element(By.TAG_NAME, "body").get_attribute("data-ready") == "1")


def _wait_map(driver, k: int) -> None:
    WebDriverWait(driver, 30).until(lambda d: d.find_element(By.ID, "map").get_attribute("data-drawn") == str(k))


def test_report_in_chromium(run_dir, driver, tmp_path):
    out = tmp_path / "report.html"
    build_report([run_dir], out, ReportOptions(details=None, page_size=4, frames=FrameOptions(max_frames=6)))
    recs = _records(run_dir)
    n_fail = sum(1 for r in recs if not r["metrics"]["success"])
    assert 0 < n_fail < len(recs)
    _open(driver, out.as_uri())
    assert driver.execute_script("return document.querySelectorAll('script[src^=\"http\"], link[href^=\"http\"]').length") == 0

    # The metrics table is there with the run's success rate.
    table = driver.find_element(By.ID, "metrics-table")
    cell = table.find_element(By.CSS_SELECTOR, 'td[data-metric="success"]')
    assert float(cell.get_attribute("data-mean")) == pytest.approx(1 - n_fail / len(recs))

    # Paging: 4 rows a page.
    assert len(_rows(driver)) == 4
    assert driver.find_element(By.ID, "ep-count").text == f"{len(recs)} of {len(recs)} episodes"

    # Filtering on failure shows only failures, all of them.
    Select(driver.find_element(By.ID, "f-outcome")).select_by_value("failure")
    seen = []
    while True:
        for tr in _rows(driver):
            assert [b.get_attribute("data-outcome") for b in tr.find_elements(By.CSS_SELECTOR, ".badge")] == ["failure"]
            seen.append(tr.get_attribute("data-id"))
        nxt = driver.find_element(By.ID, "next")
        if not nxt.is_enabled():
            break
        nxt.click()
    assert seen == [r["episode_id"] for r in recs if not r["metrics"]["success"]]
    assert driver.find_element(By.ID, "ep-count").text == f"{n_fail} of {len(recs)} episodes"

    # Clicking an episode shows its instruction, map and frames.
    Select(driver.find_element(By.ID, "f-outcome")).select_by_value("all")
    row = _rows(driver)[0]
    k = int(row.get_attribute("data-k"))
    row.click()
    _wait_map(driver, k)
    canvas = driver.find_element(By.ID, "map")
    w, h = int(canvas.get_attribute("width")), int(canvas.get_attribute("height"))
    assert (w == 640 and h <= 440) or (h == 440 and w <= 640)
    # The canvas holds the scene image and paths: many distinct colours, not a blank area.
    colours = driver.execute_script(
        "const c = document.getElementById('map'); const px = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
        "const s = new Set(); for (let i = 0; i < px.length; i += 16) s.add((px[i] << 16) | (px[i+1] << 8) | px[i+2]); return s.size;"
    )
    assert colours > 20
    frames = driver.find_elements(By.CSS_SELECTOR, "#detail .frame img")
    assert len(frames) == min(6, len(recs[k]["trajectory"]))
    assert all(driver.execute_script("return arguments[0].complete && arguments[0].naturalWidth", f) == 128 for f in frames)
    captions = [f.text for f in driver.find_elements(By.CSS_SELECTOR, "#detail .frame figcaption")]
    assert captions[0].startswith("0: ") and captions[-1].endswith("end")
    assert driver.find_element(By.ID, "instruction").text.startswith("go to the")
    driver.find_elements(By.CSS_SELECTOR, "#detail .frame")[1].click()
    assert "selected" in driver.find_elements(By.CSS_SELECTOR, "#detail .frame")[1].get_attribute("class")
    driver.execute_script("document.getElementById('episodes').scrollIntoView()")
    _artifact(driver, tmp_path, "report_browser.png")


def test_details_beyond_the_prerendered_ones(run_dir, driver, tmp_path):
    from lingonav.report.serve import make_server

    out = tmp_path / "lazy.html"
    rep = build_report([run_dir], out, ReportOptions(details=2, frames=FrameOptions(max_frames=4)))
    k = rep.n_episodes - 1
    assert k >= 2
    # Static file: an episode past the pre-rendered ones says how to get its details.
    _open(driver, out.as_uri() + "#ep=" + rep.alignment.episode_ids[k])
    WebDriverWait(driver, 20).until(lambda d: d.find_elements(By.ID, "detail-missing"))
    assert "--serve" in driver.find_element(By.ID, "detail-missing").text
    # Served: the same episode is rendered on demand.
    server = make_server(rep, out, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        _open(driver, f"http://127.0.0.1:{server.server_address[1]}/lazy.html")
        assert not (rep.assets / "episodes" / f"{k}.js").exists()
        driver.find_element(By.CSS_SELECTOR, f'#episode-table tr[data-k="{k}"]').click()
        _wait_map(driver, k)
        assert len(driver.find_elements(By.CSS_SELECTOR, "#detail .frame img")) > 0
        assert (rep.assets / "episodes" / f"{k}.js").exists()
        _artifact(driver, tmp_path, "report_browser_served.png")
    finally:
        server.shutdown()
        server.server_close()
