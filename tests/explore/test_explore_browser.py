"""The page in a real browser: Debian's chromium, headless, driven by Selenium through Debian's
chromedriver (no browser download; .ci/run installs both). One browser and one server for the
module; tiny frames and grids so each test takes a few seconds.

Clicks on the map choose c, a drag turns the view, Save TOML and Export for print download
files that are read back (the scene by the CLI's loader, the mesh by trimesh)."""
import json
import math
import shutil
import time
import urllib.request
from pathlib import Path

import pytest
import trimesh

from explore.helpers import running_server, tiny_scene
from qjulia.explore.server import Config
from qjulia.explore.state import Limits
from qjulia.fractal.classify import is_dust
from qjulia.scene import Scene

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    out = tmp_path_factory.mktemp("explore-out")
    cfg = Config(scene=tiny_scene(96), out=out, limits=Limits(max_side=256, max_rays=256 * 256, coarse_side=32,
                                                               max_resolution=48), validate=False)
    with running_server(cfg) as url:
        yield url, out, cfg


@pytest.fixture(scope="module")
def browser(served, tmp_path_factory):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    downloads = tmp_path_factory.mktemp("downloads")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1000,760",
              "--no-first-run", "--disable-extensions"):
        opts.add_argument(a)
    opts.add_experimental_option("prefs", {"download.default_directory": str(downloads),
                                           "download.prompt_for_download": False,
                                           "safebrowsing.enabled": False})
    drv = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    drv.set_script_timeout(30)
    try:
        drv.get(served[0])
        _until(drv, "return document.body.dataset.lastLevel === 'full'", 60)
        yield drv, downloads
    finally:
        drv.quit()


def _until(drv, script, timeout=20.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        v = drv.execute_script(script)
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"not true after {timeout} s: {script}")


def _file(folder: Path, pattern: str, timeout=20.0) -> Path:
    t0 = time.time()
    while time.time() - t0 < timeout:
        got = [p for p in folder.glob(pattern) if not p.name.endswith(".crdownload")]
        if got:
            return got[0]
        time.sleep(0.05)
    raise AssertionError(f"no {pattern} downloaded into {folder}: {sorted(p.name for p in folder.iterdir())}")


def _full_frame_of_current_view(drv):
    return _until(drv, "const i = document.getElementById('view');"
                       "return i.dataset.level === 'full' && Number(i.dataset.gen) === gen && i.naturalWidth > 0")


def _map_point(drv, re, im):
    """Pixel offsets from the map canvas's centre to the point (re, im)."""
    box = drv.execute_script("const r = document.getElementById('cmap').getBoundingClientRect();"
                             "return [r.width, r.height, S.cmap.re, S.cmap.im];")
    w, h, (r0, r1), (i0, i1) = box
    return (re - r0) / (r1 - r0) * w - w / 2, (i1 - im) / (i1 - i0) * h - h / 2


def test_the_page_shows_the_full_frame(browser):
    drv, _ = browser
    size = drv.execute_script("const i = document.getElementById('view'); return [i.naturalWidth, i.naturalHeight]")
    assert size == [96, 96]
    assert drv.find_element("id", "kind").text == "connected"


@pytest.mark.parametrize("re,im", [(0.45, 0.9), (-0.12, 0.75)])
def test_clicking_the_map_chooses_c(browser, re, im):
    from selenium.webdriver.common.action_chains import ActionChains
    drv, _ = browser
    cv = drv.find_element("id", "cmap")
    dx, dy = _map_point(drv, re, im)
    ActionChains(drv).move_to_element_with_offset(cv, round(dx), round(dy)).click().perform()
    c = _until(drv, f"const c = S.scene.julia.c; return Math.abs(c[0] - ({re})) < 0.02 ? c : null")
    assert math.hypot(*c[1:]) == pytest.approx(im, abs=0.02)
    word = "dust" if is_dust(c) else "connected"
    _until(drv, f"return document.getElementById('kind').textContent === '{word}'")
    _full_frame_of_current_view(drv)


def test_dragging_turns_the_view(browser):
    from selenium.webdriver.common.action_chains import ActionChains
    drv, _ = browser
    before = drv.execute_script("return [S.orbit[0], Number(document.body.dataset.frames)]")
    stage = drv.find_element("id", "stage")
    ActionChains(drv).click_and_hold(stage).move_by_offset(40, 0).move_by_offset(40, 10).release().perform()
    az = drv.execute_script("return S.orbit[0]")
    assert az == pytest.approx(before[0] - 0.4 * 80, abs=1.0)
    _full_frame_of_current_view(drv)
    frames, cam = drv.execute_script("return [Number(document.body.dataset.frames), S.cam]")
    assert frames >= before[1] + 2   # coarse, then full
    d = [p - q for p, q in zip(cam["position"], cam["look_at"])]
    assert math.degrees(math.atan2(d[0], -d[1])) == pytest.approx(az, abs=0.5)   # the server drew that orbit


def test_save_toml_downloads_the_scene(browser, served):
    drv, downloads = browser
    name = drv.find_element("id", "name")
    name.clear()
    name.send_keys("fromthepage")
    drv.find_element("id", "save-toml").click()
    got = _file(downloads, "fromthepage*.toml")
    state = drv.execute_script("return [S.scene, S.orbit]")
    assert Scene.from_toml(got) == Scene.from_toml(served[1] / "fromthepage.toml")
    from qjulia.explore.state import view_scene
    assert Scene.from_toml(got) == view_scene({"scene": state[0], "orbit": state[1]}, served[2].limits)


def test_export_a_tiny_mesh_and_download_it(browser):
    drv, downloads = browser
    for el, val in (("res", "24"), ("size-mm", "20"), ("name", "tiny")):
        e = drv.find_element("id", el)
        e.clear()
        e.send_keys(val)
    drv.execute_script("S.scene.julia.c = [-0.2, 0.8, 0, 0];")   # a connected set
    drv.find_element("id", "export").click()
    _until(drv, "return document.getElementById('dl-stl') !== null", 120)
    assert "bod" in drv.find_element("id", "report").text
    drv.find_element("id", "dl-stl").click()
    stl = _file(downloads, "tiny*.stl")
    m = trimesh.load(stl)
    assert m.is_watertight and max(m.extents) == pytest.approx(20.0, rel=1e-3)
    preview = drv.execute_script("const p = document.getElementById('preview'); return p && p.naturalWidth")
    status = json.loads(urllib.request.urlopen(
        drv.current_url + "api/jobs/" + drv.execute_script("return job")).read())
    assert status["state"] == "done" and status["result"]["report"]["faces"] == len(m.faces)
    assert preview == (384 if status["result"]["preview"] else None)


def test_touch_pinch_zooms_and_one_finger_turns(browser):
    """Touch through the DevTools protocol (what a phone sends): two fingers spreading apart
    bring the eye closer, one finger turns the view."""
    drv, _ = browser
    _full_frame_of_current_view(drv)
    drv.execute_script("document.getElementById('report').innerHTML = ''")   # the export's card off the view
    r = drv.execute_script("const r = document.getElementById('stage').getBoundingClientRect();"
                           "return [r.left + r.width / 2, r.top + r.height / 2]")
    x, y = r
    d0, az0 = drv.execute_script("return [S.scene.camera.distance, S.orbit[0]]")

    def touch(kind, pts):
        drv.execute_cdp_cmd("Input.dispatchTouchEvent", {"type": kind, "touchPoints": [
            {"x": px, "y": py, "id": i} for i, (px, py) in enumerate(pts)]})

    touch("touchStart", [(x - 20, y), (x + 20, y)])
    for k in range(1, 6):
        touch("touchMove", [(x - 20 - 10 * k, y), (x + 20 + 10 * k, y)])
    touch("touchEnd", [])
    d1 = drv.execute_script("return S.scene.camera.distance")
    assert d1 == pytest.approx(d0 * 40 / 140, rel=0.05)
    touch("touchStart", [(x, y)])
    for k in range(1, 6):
        touch("touchMove", [(x + 10 * k, y)])
    touch("touchEnd", [])
    assert drv.execute_script("return S.orbit[0]") == pytest.approx(az0 - 0.4 * 50, abs=1.0)
    _full_frame_of_current_view(drv)
