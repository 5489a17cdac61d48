"""The preview page in a real browser (Debian's headless Chromium via selenium), with the outside network cut.

Skips without chromium, chromium-driver or selenium; fails instead under LOCOMOTION_REQUIRE_BROWSER=1
(.ci/run sets it once the browser works). Screenshots go to the test's tmp dir and, when
LOCOMOTION_SCREENSHOTS names a folder, there too.
"""
from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import httpx
import pytest

from browser_support import console_errors, missing_browser, require_browser, start_chromium, wait_for

pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    reason = missing_browser()
    if reason:
        if require_browser():
            pytest.fail(reason + " (LOCOMOTION_REQUIRE_BROWSER is set)")
        pytest.skip(reason)
    driver = start_chromium(tmp_path_factory.mktemp("chromium-profile"))
    driver.set_script_timeout(30)
    yield driver
    driver.quit()


@pytest.fixture(scope="module")
def screens(tmp_path_factory):
    folder = tmp_path_factory.mktemp("screens")
    copies = os.environ.get("LOCOMOTION_SCREENSHOTS")

    def shoot(driver, name: str) -> Path:
        path = folder / f"{name}.png"
        driver.save_screenshot(str(path))
        if copies:
            Path(copies).mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, Path(copies) / path.name)
        return path

    return shoot


@pytest.fixture(scope="module")
def page(browser, start_server, shared_data):
    """The page open on a fresh server, with a session created from the page."""
    server = start_server()
    browser.get(server.url + "/")
    wait_for(browser, "return window.preview && window.preview.state.ready")
    return browser, server


def _state(driver, expression: str):
    return driver.execute_script(f"return window.preview.state.{expression}")


def _api(driver, server):
    session = driver.execute_script("return JSON.parse(sessionStorage.getItem('locomotion.session'))")
    return session["id"], httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {session['token']}"},
                                       timeout=30)


def _upload(driver, path: Path) -> None:
    before = _state(driver, "clips.length")
    driver.find_element("id", "file-input").send_keys(str(path))
    wait_for(driver, f"return window.preview.state.clips.length > {before}")


def _drop(driver, path: Path) -> None:
    """Drop a file on the drop zone, as a drag and drop from the desktop does."""
    before = _state(driver, "clips.length")
    driver.execute_script("""const [text, name] = arguments;
        const transfer = new DataTransfer();
        transfer.items.add(new File([text], name, { type: "application/octet-stream" }));
        const zone = document.querySelector('#drop-zone');
        zone.dispatchEvent(new DragEvent('dragover', { dataTransfer: transfer, bubbles: true, cancelable: true }));
        zone.dispatchEvent(new DragEvent('drop', { dataTransfer: transfer, bubbles: true, cancelable: true }));""",
                          path.read_text(), path.name)
    wait_for(driver, f"return window.preview.state.clips.length > {before}")


def _play_clip(driver, name: str) -> None:
    driver.execute_script("""const clip = window.preview.state.clips.find((c) => c.name === arguments[0]);
        document.querySelector(`li[data-clip="${clip.id}"] .play-clip`).click();""", name)
    wait_for(driver, f"const v = window.preview.state.view; return v && v.name === {json.dumps(name)} "
                     "&& window.preview.state.player.jointCount > 0")


def test_page_loads_without_console_errors_and_creates_a_session(page, screens):
    driver, server = page
    assert console_errors(driver) == []
    assert driver.find_element("id", "session-panel").is_displayed()
    assert not driver.find_element("id", "workspace").is_displayed()  # nothing to work on without a session
    screens(driver, "preview-start")
    driver.find_element("id", "with-examples").click()  # a session without the example library
    driver.find_element("id", "create-session").click()
    session_id = wait_for(driver, "return window.preview.state.session && window.preview.state.session.id")
    assert driver.find_element("id", "workspace").is_displayed()
    assert not driver.find_element("id", "session-panel").is_displayed()
    saved = driver.execute_script("return JSON.parse(sessionStorage.getItem('locomotion.session'))")
    assert saved["id"] == session_id and len(saved["token"]) > 20
    assert saved["token"] not in driver.current_url
    assert httpx.get(f"{server.url}/v1/sessions/{session_id}",
                     headers={"Authorization": f"Bearer {saved['token']}"}).json()["clips"] == 0
    assert console_errors(driver) == []


def test_an_uploaded_clip_plays_with_its_joints_frames_and_key_times(page, shared_data, screens):
    driver, server = page
    _upload(driver, shared_data / "bandai" / "walk_tired_001.bvh")
    session_id, client = _api(driver, server)
    clips = client.get(f"/v1/sessions/{session_id}/clips").json()["items"]
    assert [c["name"] for c in clips] == ["walk_tired_001"]
    clip = client.get(f"/v1/sessions/{session_id}/clips/{clips[0]['id']}").json()
    _play_clip(driver, "walk_tired_001")
    player = _state(driver, "player")
    assert player["jointCount"] == clip["joints"] == 22
    assert player["frames"] == clip["frames"] and abs(player["fps"] - clip["fps"]) < 1e-3
    assert player["actors"][0]["footprints"] == len(clip["analysis"]["stances"])
    first = _state(driver, "player.frame")
    wait_for(driver, f"return window.preview.state.player.frame !== {first}", timeout=10)
    renders = _state(driver, "player.renders")
    wait_for(driver, f"return window.preview.state.player.renders > {renders}", timeout=10)

    marks = driver.execute_script("""return [...document.querySelectorAll('#timeline .keymark')].map(
        (m) => [m.dataset.foot, m.dataset.key, Number(m.dataset.frame)]);""")
    expected = [[s["foot"], key.upper(), s[key]] for s in clip["analysis"]["stances"] for key in ("ss", "ms", "es")]
    assert sorted(marks) == sorted(expected)
    phases = driver.execute_script("return document.querySelectorAll('#timeline .phase').length")
    assert phases >= len(clip["analysis"]["stances"])

    driver.find_element("id", "play").click()  # pause, then scrub to a key time
    target = clip["analysis"]["stances"][2]["ms"]
    box = driver.execute_script("const b = document.querySelector('#timeline').getBoundingClientRect(); "
                                "return [b.width, b.height];")
    driver.execute_script("window.preview.stage.seekFrame(arguments[0]);", target)
    assert _state(driver, "player.frame") == target
    from selenium.webdriver.common.keys import Keys
    body = driver.find_element("tag name", "body")
    body.send_keys(Keys.ARROW_RIGHT)
    body.send_keys(Keys.ARROW_RIGHT)
    body.send_keys(Keys.ARROW_LEFT)
    assert _state(driver, "player.frame") == target + 1 and not _state(driver, "player.playing")
    body.send_keys(Keys.SPACE)
    assert _state(driver, "player.playing")
    body.send_keys(Keys.SPACE)
    assert driver.find_element("id", "play").text == "Play"
    assert box[0] > 500
    wait_for(driver, "return Object.keys(window.preview.state.plots).length >= 3", timeout=60)
    assert _state(driver, "plots") == {"gait": "ok", "curves": "ok", "path": "ok"}
    screens(driver, "preview-clip")
    assert _state(driver, "errors") == []
    assert console_errors(driver) == []


def _framing(driver) -> dict:
    """Where the primary skeleton's joints land in the view (normalised device coordinates, -1..1)."""
    return driver.execute_script("""const stage = window.preview.stage; const actor = stage.primary;
        stage.camera.updateMatrixWorld();
        const xs = [], ys = [];
        for (const bone of actor.dots) {
            const p = actor.worldPosition(bone).add(actor.group.position).project(stage.camera);
            xs.push(p.x); ys.push(p.y);
        }
        return {height: (Math.max(...ys) - Math.min(...ys)) / 2, left: Math.min(...xs), right: Math.max(...xs),
                bottom: Math.min(...ys), top: Math.max(...ys)};""")


@pytest.mark.parametrize("units", ["cm", "m", "inches"])
def test_the_camera_frames_the_skeleton_in_any_units(page, shared_data, screens, tmp_path, units):
    """A clip opens with its skeleton filling about half to two thirds of the view's height, inside the view,
    whether it is in centimetres (a shared take), metres or inches (synthetic walks)."""
    driver, _ = page
    from locomotion.io.bvh import write_bvh
    from locomotion.samples.synth import synth_walk
    if units == "cm":
        path = shared_data / "bandai" / "walk_happy_001.bvh"
    else:
        path = tmp_path / f"framed_{units}.bvh"
        path.write_text(write_bvh(synth_walk("basic", cycles=3, fps=30, units=units).motion))
    _drop(driver, path)
    _play_clip(driver, path.stem)
    driver.execute_script("window.preview.stage.setPlaying(false); window.preview.stage.seekFrame(0);")
    framing = _framing(driver)
    assert 0.45 <= framing["height"] <= 0.75, framing
    assert -1 < framing["left"] < framing["right"] < 1 and -1 < framing["bottom"] < framing["top"] < 1, framing
    screens(driver, f"preview-framing-{units}")
    assert _state(driver, "errors") == []


def test_a_transfer_started_from_the_page_finishes_and_its_output_plays(page, shared_data, screens):
    driver, server = page
    _drop(driver, shared_data / "bandai" / "walk_normal_001.bvh")
    ids = {c["name"]: c["id"] for c in _state(driver, "clips")}
    driver.execute_script("""
        document.querySelector('#transfer-form select[name=input]').value = arguments[0];
        document.querySelector('#sources select').value = arguments[1];
        // SS-MS: every cycle has it (MS-ES goes where a source orders ES against the other foot's SS otherwise)
        const slider = document.querySelector('#stretch input[data-phase="SS-MS"]');
        slider.value = "1.2"; slider.dispatchEvent(new Event('input'));""", ids["walk_normal_001"], ids["walk_tired_001"])
    request = driver.execute_script("return window.preview.transferRequest()")
    assert request["timing"] == [{"clip": ids["walk_tired_001"], "weight": 1}]
    assert request["stretch"] == {"SS-MS": 1.2} and request["method"] == "rhythm" and request["warp"] == "paced"
    driver.find_element("css selector", "#transfer-form button[type=submit]").click()
    wait_for(driver, "const j = window.preview.state.job; return j && j.status === 'succeeded' "
                     "&& window.preview.state.view.kind === 'job'", timeout=120)
    player = _state(driver, "player")
    assert [a["role"] for a in player["actors"]] == ["input", "source", "output"]
    assert all(a["jointCount"] == 22 for a in player["actors"])
    session_id, client = _api(driver, server)
    job_id = _state(driver, "job.id")
    report = client.get(f"/v1/sessions/{session_id}/jobs/{job_id}/report").json()
    assert player["actors"][2]["frames"] == report["output_frames"]
    first = _state(driver, "player.actors[2].frame")
    wait_for(driver, f"return window.preview.state.player.actors[2].frame !== {first}", timeout=10)
    marks = driver.execute_script("return document.querySelectorAll('#timeline .keymark').length")
    assert marks == len(report["output_keytimes"])
    assert player["actors"][2]["footprints"] == len(report["output_keytimes"]) // 3  # one per output stance
    wait_for(driver, "return Object.keys(window.preview.state.plots).length >= 6", timeout=120)
    plots = _state(driver, "plots")
    assert {"gait", "curves", "phases", "upper-body", "warp", "path"} <= set(plots), plots
    assert set(plots.values()) == {"ok"}, plots
    driver.execute_script("document.querySelector('#layout').value = 'overlay'; "
                          "document.querySelector('#layout').dispatchEvent(new Event('change'));")
    screens(driver, "preview-transfer")
    driver.execute_script("document.querySelector('#plots').scrollIntoView()")
    screens(driver, "preview-transfer-plots")
    driver.execute_script("window.scrollTo(0, 0)")
    if report.get("quality"):
        assert driver.find_elements("css selector", "#quality table tr")
    # The quality block's layout (as the naturalness measures write it): a column per clip, then warnings.
    measures = {"max_frame_change_ratio": 1.2, "arm_leg_correlation": {"left": 0.9, "right": 0.8},
                "head_orientation_range_deg": 11.5, "hinge_violations": {"count": 0}}
    driver.execute_script("window.preview.showQuality(arguments[0])", {
        "input": {"name": "input walk", **measures}, "sources": [{"name": "source tired", **measures}],
        "output": {"name": "output walk", **measures}, "phase_factors": {"SS_L-MS_L": 1.1},
        "most_compressed": {"phase": "SS_L-MS_L", "factor": 1.1}, "most_stretched": None,
        "warnings": ["arms: the left arm's swing correlates 0.52 with the opposite leg"]})
    headers = [h.text for h in driver.find_elements("css selector", "#quality thead th")]
    assert headers == ["measure", "input walk", "source tired", "output walk"]
    rows = {row.find_element("css selector", "td").text: [td.text for td in row.find_elements("css selector", "td")[1:]]
            for row in driver.find_elements("css selector", "#quality tbody tr")}
    assert rows["max frame change ratio"] == ["1.200"] * 3 and rows["arm leg correlation left"] == ["0.900"] * 3
    assert rows["hinge violations count"] == ["0"] * 3 and rows["most compressed factor"] == ["1.100"]
    assert [li.text for li in driver.find_elements("css selector", "#quality .quality-warnings li")] == [
        "arms: the left arm's swing correlates 0.52 with the opposite leg"]
    driver.execute_script("window.preview.showQuality(arguments[0], 'quality')", report.get("quality"))
    assert _state(driver, "errors") == []
    assert console_errors(driver) == []


def test_a_synthesis_along_a_path_clicked_on_the_ground(page, screens):
    driver, server = page
    from selenium.webdriver.common.action_chains import ActionChains
    ids = {c["name"]: c["id"] for c in _state(driver, "clips")}
    driver.find_element("css selector", '.tab[data-tab="synthesize-form"]').click()
    driver.execute_script("""const select = document.querySelector('#synthesize-form select[name=input]');
        select.value = arguments[0]; select.dispatchEvent(new Event('change'));""", ids["walk_normal_001"])
    wait_for(driver, "const v = window.preview.state.view; return v && v.name === 'walk_normal_001'")
    if _state(driver, "player.playing"):
        driver.find_element("id", "play").click()
    canvas = driver.find_element("id", "viewport")
    for dx, dy in ((-60, 150), (90, 60), (240, 90)):
        ActionChains(driver).move_to_element_with_offset(canvas, dx, dy).click().perform()
    assert _state(driver, "path.length") == 3
    points = [p["clip"] for p in _state(driver, "path")]
    leg = next(c for c in _state(driver, "clips") if c["name"] == "walk_normal_001")
    assert all(len(p) == 2 for p in points)
    screens(driver, "preview-path")
    driver.execute_script("document.querySelector('#schedule select').value = arguments[0];", ids["walk_tired_001"])
    request = driver.execute_script("return window.preview.synthesizeRequest()")
    assert request["path"] == {"points": points} and request["schedule"] == [{"timing": ids["walk_tired_001"]}]
    assert leg
    driver.find_element("css selector", "#synthesize-form button[type=submit]").click()
    wait_for(driver, "const j = window.preview.state.job; return j && ['succeeded', 'failed'].includes(j.status) "
                     "&& (j.status === 'failed' || window.preview.state.view.kind === 'job')", timeout=180)
    assert _state(driver, "job.status") == "succeeded", _state(driver, "errors")
    if not _state(driver, "player.playing"):
        driver.find_element("id", "play").click()
    player = _state(driver, "player")
    assert [a["role"] for a in player["actors"]] == ["input", "source", "output"]
    first = _state(driver, "player.actors[2].frame")
    wait_for(driver, f"return window.preview.state.player.actors[2].frame !== {first}", timeout=10)
    wait_for(driver, "return Object.keys(window.preview.state.plots).length >= 3", timeout=120)
    assert set(_state(driver, "plots")) == {"gait", "curves", "path"}
    session_id, client = _api(driver, server)
    report = client.get(f"/v1/sessions/{session_id}/jobs/{_state(driver, 'job.id')}/report").json()
    segments = driver.execute_script("return document.querySelectorAll('#timeline .segment').length")
    assert segments == len(report["segments"]) >= 1
    assert len(driver.find_elements("css selector", "#quality table tr")) >= 4
    assert set(_state(driver, "plots").values()) == {"ok"}
    screens(driver, "preview-synthesis")
    assert console_errors(driver) == []


def test_deleting_a_clip_from_the_page(page):
    driver, server = page
    session_id, client = _api(driver, server)
    before = [c["id"] for c in client.get(f"/v1/sessions/{session_id}/clips").json()["items"]]
    victim = before[0]
    driver.find_element("css selector", f'li[data-clip="{victim}"] .delete-clip').click()
    driver.switch_to.alert.accept()
    wait_for(driver, f"return !window.preview.state.clips.some((c) => c.id === {victim!r})")
    after = [c["id"] for c in client.get(f"/v1/sessions/{session_id}/clips").json()["items"]]
    assert after == before[1:]


def test_leaving_and_pasting_a_session_id_and_token(page):
    driver, server = page
    saved = driver.execute_script("return JSON.parse(sessionStorage.getItem('locomotion.session'))")
    driver.find_element("id", "forget-session").click()
    assert driver.execute_script("return sessionStorage.getItem('locomotion.session')") is None
    assert driver.find_element("id", "session-panel").is_displayed()
    driver.find_element("id", "join-id").send_keys(saved["id"])
    driver.find_element("id", "join-token").send_keys("not-the-token")
    driver.find_element("css selector", "#join-session button[type=submit]").click()
    wait_for(driver, "return document.querySelector('#message').textContent.includes('cannot be used')")
    assert driver.find_element("id", "session-panel").is_displayed()
    driver.find_element("id", "join-token").clear()
    driver.find_element("id", "join-token").send_keys(saved["token"])
    driver.find_element("css selector", "#join-session button[type=submit]").click()
    wait_for(driver, f"return (window.preview.state.session || {{}}).id === {saved['id']!r}")
    assert driver.execute_script("return JSON.parse(sessionStorage.getItem('locomotion.session'))") == saved
    assert saved["token"] not in driver.current_url
    driver.get_log("browser")  # the refused token's 401 is expected; later checks start clean here


def test_the_page_used_nothing_but_the_server_and_the_outside_is_cut(page):
    driver, server = page
    resources = driver.execute_script("return performance.getEntriesByType('resource').map((r) => r.name)")
    assert resources and all(url.startswith(server.url) or url.startswith(("blob:", "data:")) for url in resources), \
        [u for u in resources if not u.startswith(server.url)]
    outcome = driver.execute_async_script("""const done = arguments[arguments.length - 1];
        fetch('http://example.com/').then(() => done('reached'), (e) => done('blocked'));""")
    assert outcome == "blocked"


@pytest.mark.parametrize("path, ready", [
    ("/docs", "return document.querySelectorAll('.opblock').length"),
    ("/redoc", "return document.querySelectorAll('[data-section-id]').length"),
])
def test_the_api_docs_render_offline(page, screens, path, ready):
    driver, server = page
    console_errors(driver)
    driver.get(server.url + path)
    count = wait_for(driver, ready, timeout=60)
    assert count >= 10
    time.sleep(0.2)
    screens(driver, f"docs{path.replace('/', '-')}")
    # ReDoc's bundle always asks for its "API docs by Redocly" logo from its CDN (no option turns it off);
    # cut off, the image fails and ReDoc hides it. Nothing else may fail.
    errors = [e for e in console_errors(driver) if not e.startswith("https://cdn.redoc.ly/redoc/logo-mini.svg ")]
    assert errors == []
