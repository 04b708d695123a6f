"""docs/explore.png: a screenshot of the explorer's page in Debian's headless chromium (through
Selenium and chromedriver), on a bundled example, after a small export so the print report
shows.

    python tools/explore_screenshot.py                       # examples/classic.toml -> docs/explore.png
    python tools/explore_screenshot.py --scene examples/crane.toml -o /tmp/crane.png
"""
from __future__ import annotations

import argparse
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _until(drv, script, timeout):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if drv.execute_script(script):
            return
        time.sleep(0.1)
    raise SystemExit(f"timed out waiting for: {script}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default=str(ROOT / "examples" / "classic.toml"))
    ap.add_argument("-o", "--output", default=str(ROOT / "docs" / "explore.png"))
    ap.add_argument("--size", default="1280x900", help="browser window WxH")
    ap.add_argument("--grid", type=int, default=96, help="the export's mesh grid")
    args = ap.parse_args()
    import uvicorn
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    from qjulia.explore.server import Config, create_app
    from qjulia.scene import Scene
    w, h = (int(x) for x in args.size.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        cfg = Config(scene=Scene.from_toml(args.scene), out=Path(tmp), port=sock.getsockname()[1],
                     source=Path(args.scene).name)
        server = uvicorn.Server(uvicorn.Config(create_app(cfg), log_level="warning"))
        th = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
        th.start()
        while not server.started:
            time.sleep(0.05)
        opts = webdriver.ChromeOptions()
        opts.binary_location = "/usr/bin/chromium"
        for a in ("--headless=new", "--no-sandbox", "--disable-gpu", f"--window-size={w},{h}", "--hide-scrollbars"):
            opts.add_argument(a)
        drv = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)
        try:
            drv.get(f"http://127.0.0.1:{cfg.port}/")
            _until(drv, "return document.body.dataset.lastLevel === 'full'", 300)
            res = drv.find_element("id", "res")
            res.clear()
            res.send_keys(str(args.grid))
            drv.find_element("id", "export").click()
            _until(drv, "return document.body.dataset.exported === '1' && "
                        "[...document.querySelectorAll('#report img')].every(i => i.complete)", 600)
            drv.execute_script("document.getElementById('panel').scrollTop = 0")
            _until(drv, "return document.body.dataset.lastLevel === 'full'", 300)
            time.sleep(0.3)
            Path(args.output).parent.mkdir(parents=True, exist_ok=True)
            drv.save_screenshot(args.output)
        finally:
            drv.quit()
            server.should_exit = True
            th.join(10)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
