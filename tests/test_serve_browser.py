"""The collection server driven by a real headless Chromium (Debian's ``chromium`` + ``chromium-driver``, through
Selenium): the participant joins through the recruitment link, consents, plays two episodes with key presses
(masked first, then unmasked); the canvas is black outside the blindfold's disc in the masked one; afterwards
the datasets hold the raw frames of exactly those two episodes, with their participant and condition.

Set ``LEROBOT_BLINDFOLD_SERVE_SCREENSHOT=docs/serve_participant.png`` to save a screenshot of the masked page (for the README)."""

from __future__ import annotations

import base64
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from serve_helpers import make_study, read_dataset, replay

from lerobot_blindfold.procgen.gym_env import MazeEnv
from lerobot_blindfold.serve.assignment import plan_for
from lerobot_blindfold.serve.protocol import MOVES
from lerobot_blindfold.serve.server import ServerThread

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(not (CHROMIUM and DRIVER), reason="needs Debian's chromium and chromium-driver "
                                "(.ci/setup installs them with apt)")
WAIT_S = 300  # a deadline for a loaded machine, not a speed check
KEYS = ["ARROW_UP", "ARROW_LEFT", "ARROW_DOWN", "ARROW_RIGHT"]
NAMES = {"ARROW_UP": "up", "ARROW_LEFT": "left", "ARROW_DOWN": "down", "ARROW_RIGHT": "right"}
LIMIT = 4  # steps per episode: four key presses end each one


@pytest.fixture
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu",
                "--window-size=620,860", "--force-device-scale-factor=1"):
        options.add_argument(arg)
    driver = webdriver.Chrome(options=options, service=Service(DRIVER))
    driver.set_page_load_timeout(WAIT_S)
    try:
        yield driver
    finally:
        driver.quit()


def canvas(driver) -> np.ndarray:
    """The canvas's pixels as the participant sees them (RGB, 512 x 512)."""
    url = driver.execute_script("return document.getElementById('view').toDataURL('image/png')")
    png = np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8)
    return cv2.imdecode(png, cv2.IMREAD_COLOR)[..., ::-1]


def play_episode(driver, wait, env: MazeEnv, masked: bool, screenshot: str | None) -> list[int]:
    """Press LIMIT arrow keys, one per frame, checking the canvas after each; the actions the env took."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    step = lambda: driver.find_element("id", "view").get_attribute("data-step")  # noqa: E731
    wait.until(lambda d: step() == "0")
    actions = []
    for i in range(LIMIT + 1):
        shown = canvas(driver)
        rr, cc = np.mgrid[:512, :512]
        row, col = env.agent_pixel(512)
        dist2 = (rr - row) ** 2 + (cc - col) ** 2
        if masked:
            assert shown[dist2 > (512 / 8 + 12) ** 2].max() <= 16, f"step {i}: the canvas is not black outside the disc"
            inside = dist2 < (512 / 8 - 8) ** 2
            assert np.abs(shown[inside].astype(int) - env.render()[inside]).mean() < 6  # the game itself
        else:
            assert (shown.max(axis=2) > 40).mean() > 0.5  # the whole level is drawn
        if i == 1 and screenshot:
            driver.save_screenshot(screenshot)
        if i == LIMIT:
            return actions
        key = KEYS[i % len(KEYS)]
        ActionChains(driver).send_keys(getattr(Keys, key)).perform()
        actions.append(MOVES["maze"][NAMES[key]])
        _, _, terminated, _, _ = env.step(actions[-1])
        wait.until(lambda d, n=str(i + 1): step() == n)  # one step per key press
        if terminated:  # reached the cheese early (not on these levels, but then the episode is over)
            return actions
    return actions


def test_a_participant_in_chromium_consents_plays_two_episodes_and_the_datasets_hold_them_raw(tmp_path: Path,
                                                                                              browser) -> None:
    from selenium.webdriver.support.ui import WebDriverWait

    study = make_study(participants=1, max_steps=LIMIT, games=[{"game": "maze", "levels": "123457:123458"}],
                       levels="masked_first")  # one person, one level: masked, then unmasked
    wait = WebDriverWait(browser, WAIT_S)
    visible = lambda name: browser.find_element("id", name).is_displayed()  # noqa: E731
    plan = plan_for(study, 0)
    assert [ep.condition for ep in plan] == ["masked", "unmasked"]
    played = []
    with ServerThread(study, tmp_path / "study") as srv:
        browser.get(f"{srv.url}/join/{srv.server.participants.join_token}")
        browser.find_element("css selector", "form button").click()  # "Take part": POST, then the own page
        wait.until(lambda d: "/p/" in d.current_url and visible("consent"))
        assert "version v7" in browser.find_element("id", "consent").text
        assert not browser.find_element("id", "consent-button").is_enabled()  # not before the box is ticked
        browser.find_element("id", "agree").click()
        browser.find_element("id", "consent-button").click()
        for k, ep in enumerate(plan):
            wait.until(lambda d: visible("card") and d.find_element("id", "next-button").is_displayed())
            assert ep.condition in browser.find_element("id", "card-text").text
            if k > 0:  # the last episode is saved: its "Saving…" is gone
                assert "Out of steps." in browser.find_element("id", "card-text").text
                assert browser.find_element("id", "message").text == ""
            browser.find_element("id", "next-button").click()
            env = MazeEnv(render_mode="rgb_array")
            env.reset(options={"level_seed": ep.level})
            shot = os.environ.get("LEROBOT_BLINDFOLD_SERVE_SCREENSHOT") if k == 0 else None
            played.append(play_episode(browser, wait, env, ep.condition == "masked", shot))
        wait.until(lambda d: visible("finished"))  # the last acknowledgement went in: the plan is done
        assert browser.find_element("id", "progress").get_attribute("value") == "2"
        out = srv.server.out
    for ep, actions in zip(plan, played, strict=True):  # the server has stopped: the journal is in the datasets
        rows, per = read_dataset(out, ep.dataset)
        assert [(r["participant"], r["condition"], r["level"]) for r in rows] == [("p000", ep.condition, ep.level)]
        assert rows[0]["masked"] is (ep.condition == "masked") and rows[0]["consent_version"] == "v7"
        assert list(per) == [0] and per[0]["action"] == actions
        raw, _ = replay(ep.level, actions)
        assert all(np.array_equal(a, b) for a, b in zip(per[0]["image"], raw, strict=True))  # raw, not masked
        assert min(per[0]["latency"]) >= 0  # the browser measured every step's key-to-frame time
