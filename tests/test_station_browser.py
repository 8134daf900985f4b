"""The operator station in a real browser, over the whole real-time graph.

Debian's chromium (headless) driven by Selenium through Debian's chromium-driver loads
the page from ``operator_station`` while sim_node (MuJoCo hand, real time),
policy_node, feedback_node and game run as processes. Skipped, with the reason, only
when chromium or chromedriver is absent (``./bihap setup`` as root installs both).

Then, on the same graph, a recorded "human-style" study: 2 subjects x 2 conditions x 1
short trial played through the page protocol by :func:`bihap_eval.station.client.play_trial`
(a script, not people: the station labels the trials ``simulated operators``), and
``./bihap experiment game --from-bags`` turns the bags into Table III rows.

Every wait is on an event or a predicate (page state, topic message, log line);
timeouts only bound hangs. ``BIHAP_STATION_SCREENSHOT=PATH`` also writes the screenshot
there (``doc/station.png`` is made that way).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import sys
from pathlib import Path

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy

from bihap_msgs.msg import GameScore

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium")
CHROMEDRIVER = shutil.which("chromedriver")
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def yaw_of(m: PoseStamped) -> float:
    q = m.pose.orientation
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


@pytest.fixture
def checkpoint(tmp_path) -> Path:
    """A snapshot of the shipped policy (training may rewrite checkpoints meanwhile)."""
    from bihap_policy.policy import SHIPPED_POLICY

    if not Path(SHIPPED_POLICY).is_file():
        pytest.skip("no shipped policy checkpoint")
    dst = tmp_path / "policy.pt"
    shutil.copy(SHIPPED_POLICY, dst)
    return dst


def start_graph(launch_node, checkpoint: Path, study_dir: Path, game: dict, station: dict) -> str:
    """sim + policy + feedback + game + station in real time; the station's URL."""
    launch_node("bihap_sim", "sim_node", params={"mode": "realtime", "seed": 0, "initial_yaw": 0.0,
                                                  "reset_on_drop": True})
    launch_node("bihap_policy", "policy_node", params={"checkpoint": str(checkpoint), "torch_threads": 1})
    launch_node("bihap_feedback", "feedback_node")
    launch_node("bihap_eval", "game", params={"trigger": "pose", **game})
    st = launch_node("bihap_eval", "operator_station", params={
        "port": 0, "study_dir": str(study_dir), "countdown": 0.5, **station})
    return st.wait_for_output(r"serving (http://\S+/)", timeout=120.0).group(1)


@pytest.fixture
def browser():
    if not (CHROMIUM and CHROMEDRIVER):
        pytest.skip("Debian's chromium and chromium-driver are not installed (./bihap setup as root installs "
                    "them; or: apt-get install chromium chromium-driver)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1280,1000", "--force-device-scale-factor=1", "--disable-extensions",
                "--no-first-run", "--disable-background-networking"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    try:
        yield driver
    finally:
        driver.quit()


def view(driver) -> dict:
    return driver.execute_script("return window.bihap ? window.bihap.view() : null") or {}


def wait_page(driver, predicate, timeout: float, what: str) -> dict:
    """Poll the page's own numbers (window.bihap.view()) until ``predicate``; the view."""
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.support.ui import WebDriverWait

    try:
        return WebDriverWait(driver, timeout, poll_frequency=0.05).until(lambda d: (lambda v: v if predicate(v)
                                                                                    else None)(view(d)))
    except TimeoutException:
        raise AssertionError(f"{what} within {timeout:g} s; the page shows {json.dumps(view(driver))[:1500]}") \
            from None


def keyboard_operator(driver, done, timeout: float) -> None:
    """Tap Shift+-> / Shift+<- (0.15 rad/s while held) towards the target until ``done(view)``.

    A person-like loop: look at the red dot, tap, give the hand a moment (the reaction
    pause paces the loop; nothing is asserted on time).
    """
    import threading
    import time

    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    deadline = time.monotonic() + timeout
    pause = threading.Event()
    while True:
        v = view(driver)
        if done(v):
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"the keyboard operator did not get there within {timeout:g} s: {v}")
        e = ((v.get("state") or {}).get("dot") or {}).get("error")
        if e is not None and abs(e) > 0.008:
            key = Keys.ARROW_RIGHT if e > 0 else Keys.ARROW_LEFT   # e = goal - cube: -> turns the cube CCW
            ActionChains(driver).key_down(Keys.SHIFT).key_down(key).pause(0.04).key_up(key).key_up(
                Keys.SHIFT).perform()
        pause.wait(0.25)


def test_the_game_in_chromium_and_a_recorded_study(launch_node, probe, browser, checkpoint, tmp_path):
    """One real-time graph: the page in chromium (keys -> EF_t -> hand -> dot; a scored trial), then a
    scripted 2 x 2 study through the page protocol, then ``./bihap experiment game --from-bags``."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    from bihap_eval.experiments.cli import main as experiment
    from bihap_eval.station.client import OperatorStyle, StationClient, run_session

    # the game's targets lie within +-0.01 rad of 0 (a cube held near 0 can score) ...
    study = tmp_path / "study"
    url = start_graph(launch_node, checkpoint, study,
                      game={"min_jump": 0.0, "max_jump": 0.01, "target_range": 0.01, "seed": 3},
                      station={"subject": "B01", "trials": 1, "trial_duration": 30.0, "warmup": 0.5, "seed": 3,
                               "operators": "simulated operators"})
    ef = probe.subscribe("/bihap/end_effect_target", PoseStamped, RELIABLE)
    cube = probe.subscribe("/bihap/object/pose", PoseStamped, 10)
    scores = probe.subscribe("/bihap/game/score", GameScore, RELIABLE)
    browser.get(url)
    v = wait_page(browser, lambda v: v.get("connected") and v.get("control", {}).get("you") and v.get("state")
                  and v["state"]["object_yaw"] is not None and v["state"]["goal"] is not None
                  and v["state"]["study"].get("game_ready"), 120.0,
                  "the page did not get control and a running graph")
    assert browser.find_element(By.ID, "control").text == "you control"
    assert v["config"]["game"]["theta_s"] == pytest.approx(0.028)

    # Home: EF_t 0; then hold -> : EF_t on the topic goes up, the hand turns the cube, the red dot moves right
    body = browser.find_element(By.TAG_NAME, "body")
    body.send_keys(Keys.HOME)
    ef.wait_for(1, 30.0, lambda m: abs(yaw_of(m)) < 1e-9)
    v0 = wait_page(browser, lambda v: v["state"]["object_yaw"] is not None and abs(v["state"]["object_yaw"]) < 0.1
                   and v["dotX"] is not None, 60.0, "the cube did not settle near 0")
    before = {id(m) for m in ef.snapshot()}  # (wait_for counts every logged match: only new ones here)
    ActionChains(browser).key_down(Keys.ARROW_RIGHT).perform()
    try:
        ef.wait_for(1, 60.0, lambda m: id(m) not in before and yaw_of(m) > 0.3)
    finally:
        ActionChains(browser).key_up(Keys.ARROW_RIGHT).perform()
    cube.wait_for(1, 60.0, lambda m: yaw_of(m) > 0.15)
    v1 = wait_page(browser, lambda v: v["dotX"] is not None and v["dotX"] > v0["dotX"] + 0.2, 30.0,
                   "the red dot did not move with the cube")
    assert v1["region"] == "green" and browser.find_element(By.ID, "region").text == "Far From Target"

    # ... a trial: tapped towards the target like a person, the score counts while the dot is white
    body.send_keys(Keys.HOME)
    wait_page(browser, lambda v: v["state"]["object_yaw"] is not None and abs(v["state"]["object_yaw"]) < 0.05,
              60.0, "the cube did not come back")
    browser.find_element(By.ID, "start").click()
    run = wait_page(browser, lambda v: v["state"]["study"]["phase"] == "running", 30.0, "the trial did not start")
    game_trial = run["state"]["study"]["game_trial"]
    keyboard_operator(browser, lambda v: (v.get("score") or 0) >= 3 and v["state"]["score"]["trial"] == game_trial
                      or v["state"]["study"]["phase"] != "running", timeout=90.0)
    v = view(browser)
    assert v["state"]["score"]["trial"] == game_trial and v["score"] >= 3, f"the page's score did not count: {v}"
    shot = tmp_path / "station.png"
    browser.save_screenshot(str(shot))
    assert shot.stat().st_size > 10_000
    if os.environ.get("BIHAP_STATION_SCREENSHOT"):
        shutil.copy(shot, os.environ["BIHAP_STATION_SCREENSHOT"])
    browser.find_element(By.ID, "stop").click()          # the rest of the 30 s is not needed
    done = wait_page(browser, lambda v: v["state"]["study"]["phase"] == "done", 30.0, "the trial did not stop")
    assert done["state"]["study"]["done"][0]["outcome"] == "aborted"
    trial = [m for m in scores.snapshot() if m.trial == game_trial]
    points = [b for a, b in zip(trial, trial[1:]) if b.fit_count > a.fit_count]
    assert len(points) >= 3 and all(b.region == GameScore.REGION_WHITE for b in points), \
        "a point outside the white region"

    # a scripted study through the page protocol: 2 subjects x 2 conditions x 1 trial of 2.5 s (the page
    # closes its socket first: the script's page takes control)
    browser.get("about:blank")
    page = StationClient(url)
    page.connect(timeout=60.0)
    try:
        styles = {"P1": OperatorStyle(reaction=0.25, gain=2.5), "P2": OperatorStyle(reaction=0.35, gain=1.8)}
        for n, (subject, style) in enumerate(styles.items()):
            for condition in ("on", "off"):
                got = run_session(page, subject=subject, condition=condition, scene="discrete", trials=1,
                                  style=style, timeout_per_trial=60.0, seed=n, trial_duration=2.5)
                assert [d["outcome"] for d in got] == ["completed"]
    finally:
        page.close()

    # ./bihap experiment game --from-bags (the command's own entry point, in this process)
    out = tmp_path / "out"
    assert experiment(["game", "--from-bags", str(study), "--out", str(out), "--allow-dirty"]) == 0
    r = json.loads((out / "game.json").read_text())
    assert r["operators"] == "simulated operators" and len(r["trials"]) == 4
    assert [s["reason"] for s in r["skipped"]] == ["trial aborted"]           # the browser's stopped trial
    assert {(row["scene"], row["feedback"]) for row in r["rows"]} == {("discrete", "on"), ("discrete", "off")}
    assert all(set(row["ours"]) == {"P1", "P2"} for row in r["rows"])
    assert r["cross_check"]["node_matches_bag"] == 4        # the bag's replay equals the game node's score
    assert r["model"]["n"] == 4 and "feedback" in r["model"]["formula"]
    from bihap_eval.experiments.game.experiment import table_lines
    print("\n".join(table_lines(r)), file=sys.stderr)
