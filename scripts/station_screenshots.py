"""Screenshots of the study station for the README: the dashboard with two participants and a
participant's page mid-step, taken in Chromium from a real station on localhost.

    python scripts/station_screenshots.py [--out docs]
"""

from __future__ import annotations

import argparse
import socket
import tempfile
import threading
import time
from pathlib import Path

import uvicorn
from playwright.sync_api import sync_playwright

from perturb_robot.web.app import StationApp
from perturb_robot.web.station import Station

QUICK = {"offline_episodes": 20_000, "round_episodes": 2_000, "decision_episodes": 100}
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs")
    out = Path(ap.parse_args().out)
    station = Station(tempfile.mkdtemp(), cfg=QUICK)
    web = StationApp(station, token="readme")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(web.app, port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    url = f"http://127.0.0.1:{port}"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        ctx = b.new_context(viewport={"width": 1100, "height": 760})
        dash = ctx.new_page()
        dash.goto(f"{url}/?token=readme")
        for pid in ("P01", "P02"):
            dash.fill("#pid", pid)
            dash.click("#create button[type=submit]")
            dash.locator(f"tr[data-participant='{pid}'] button.start").click()
        page = ctx.new_page()
        page.goto(url + station.status()[0]["link"])
        page.click("#begin")
        # Answer the robot's openings until the participant opens a step, then pick two fires.
        for _ in range(10):
            page.wait_for_selector("body[data-kind='initiate'], body[data-kind='respond'], "
                                   "body[data-kind='choose']")  # fmt: skip
            kind = page.locator("body").get_attribute("data-kind")
            if kind == "initiate":
                break
            page.keyboard.press("y" if kind == "respond" else "b")
            page.wait_for_function(f"document.body.dataset.kind !== '{kind}'")
        page.click(".choices[data-row='human'] button[data-action='1']")
        page.click(".choices[data-row='robot'] button[data-action='3']")
        page.wait_for_timeout(300)
        page.screenshot(path=str(out / "station_participant.png"))
        dash.bring_to_front()
        dash.wait_for_timeout(1500)
        dash.screenshot(path=str(out / "station_dashboard.png"))
        b.close()
    server.should_exit = True
    station.shutdown()
    print(f"wrote {out / 'station_dashboard.png'} and {out / 'station_participant.png'}")


if __name__ == "__main__":
    main()
