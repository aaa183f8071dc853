"""The study station in a real browser: Playwright drives Debian's Chromium against
``perturb-robot serve``'s app on localhost. A scripted participant clicks through a quick
session; its log validates and ``analyze`` reads it; the Likert answers are the ones clicked; a
reload mid-round loses and duplicates nothing; two participants play at once; the dashboard and
its API refuse a missing token."""

from __future__ import annotations

import json
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("playwright.sync_api")
uvicorn = pytest.importorskip("uvicorn")

from playwright.sync_api import sync_playwright  # noqa: E402

from perturb_robot.team.log import read_log  # noqa: E402
from perturb_robot.web.app import StationApp  # noqa: E402
from perturb_robot.web.station import Station  # noqa: E402

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not Path(CHROMIUM).exists():
    pytest.skip("no Chromium here (apt-get install chromium)", allow_module_level=True)

ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
QUICK = {
    "offline_episodes": 2000,
    "round_episodes": 200,
    "decision_episodes": 20,
    "horizon_rounds": 2,
    "test_tasks": ((9, 2),),
}
TOKEN = "test-token-123"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, log_dir: Path, embodiment: str = "none", **station) -> None:
        self.station = Station(log_dir, cfg=QUICK, embodiment=embodiment, **station)
        self.web = StationApp(self.station, token=TOKEN)
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        cfg = uvicorn.Config(self.web.app, host="127.0.0.1", port=self.port, log_level="warning")
        self.server = uvicorn.Server(cfg)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            assert time.monotonic() < deadline, "server did not start"
            time.sleep(0.05)

    def close(self) -> None:
        self.server.should_exit = True
        self.thread.join(10)


@pytest.fixture
def server(tmp_path):
    s = Server(tmp_path / "logs")
    yield s
    s.close()


@pytest.fixture(scope="module")
def pw():
    with sync_playwright() as p:
        yield p


@pytest.fixture(scope="module")
def browser(pw):
    b = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
    yield b
    b.close()


def _dashboard(browser, server):
    ctx = browser.new_context()
    page = ctx.new_page()
    page.goto(f"{server.url}/?token={TOKEN}")
    page.wait_for_selector("#connection:text('live')")
    return ctx, page


def _create_and_start(page, pid: str, condition: str = "auto") -> str:
    page.fill("#pid", pid)
    page.select_option("#condition", condition)
    page.click("#create button[type=submit]")
    row = page.locator(f"tr[data-participant='{pid}']")
    row.wait_for()
    row.locator("button.start").click()
    page.wait_for_selector(f"tr[data-participant='{pid}'][data-state='running']")
    return row.locator("a.plink").get_attribute("href")


LIKERT_PATTERN = [5, 4, 2, 1, 3]


def _play(
    page,
    *,
    stop_after: int | None = None,
    reload_at: int | None = None,
    seen: set | None = None,
    patience: float | None = None,
) -> dict:
    """Answer every prompt by clicking until the study is complete; returns what was clicked.
    ``seen``: prompts already answered (kept across calls); ``patience``: return when no new
    prompt comes within that many seconds (to take turns between pages)."""
    clicked: dict = {"likert": [], "likert_titles": [], "prompts": 0, "reloaded": False}
    seen = set() if seen is None else seen
    deadline = time.monotonic() + 240
    idle_since = time.monotonic()
    while time.monotonic() < deadline:
        body = page.locator("body")
        phase, pid, kind = (
            body.get_attribute(a) for a in ("data-phase", "data-prompt", "data-kind")
        )
        if phase == "done":
            return clicked
        if not pid or pid in seen:
            if patience is not None and time.monotonic() - idle_since > patience:
                return clicked
            page.wait_for_timeout(50)
            continue
        idle_since = time.monotonic()
        if reload_at is not None and not clicked["reloaded"] and clicked["prompts"] == reload_at:
            clicked["reloaded"] = True
            page.reload()
            page.wait_for_selector("body[data-prompt]:not([data-prompt=''])")
            after = page.locator("body").get_attribute("data-prompt")
            clicked["prompt_before_reload"], clicked["prompt_after_reload"] = pid, after
            continue
        seen.add(pid)
        clicked["prompts"] += 1
        n = clicked["prompts"]
        if kind == "continue":
            page.click("#begin")
        elif kind == "initiate":
            page.click(".choices[data-row='human'] button[data-action='1']")
            if n % 2:
                page.click(".choices[data-row='robot'] button[data-action='3']")
                page.click("#do-suggest")
            else:
                page.keyboard.press("u")
        elif kind == "respond":
            if n % 3:
                page.keyboard.press("y")
            else:
                page.click(".choices[data-row='reject'] button[data-action='2']")
        elif kind == "choose":
            page.keyboard.press("c")
        elif kind == "likert":
            statements = page.locator("form#likert .statement")
            answers = {}
            for i in range(statements.count()):
                st = statements.nth(i)
                v = LIKERT_PATTERN[i % len(LIKERT_PATTERN)]
                st.locator(f"input[value='{v}']").check()
                answers[st.get_attribute("data-key")] = v
            page.click("#do-likert")
            clicked["likert"].append(answers)
            clicked["likert_titles"].append(page.locator("#likert-title").inner_text())
        if stop_after is not None and n >= stop_after:
            return clicked
    raise AssertionError(f"the session did not finish; last phase {phase!r}, prompt {pid!r}")


def _steps(log: Path) -> list[tuple]:
    return [(r["session"], r["round"], r["step"]) for r in read_log(log) if r["kind"] == "step"]


def test_dashboard_refuses_a_missing_token(browser, server):
    page = browser.new_page()
    resp = page.goto(server.url + "/")
    assert resp.status == 401
    assert "token" in page.content().lower()
    api = page.request.get(server.url + "/api/status")
    assert api.status == 401
    wrong = page.request.get(server.url + "/api/status", headers={"Authorization": "token nope"})
    assert wrong.status == 401
    closed = page.evaluate(
        """(url) => new Promise((done) => {
            const ws = new WebSocket(url);
            ws.onopen = () => done("open");
            ws.onclose = (e) => done("closed");
        })""",
        server.url.replace("http", "ws") + "/ws/dashboard",
    )
    assert closed == "closed"
    assert page.request.get(server.url + "/p/not-a-secret").status == 404
    page.close()


def test_scripted_participant_plays_a_session_end_to_end(browser, server, tmp_path):
    ctx, dash = _dashboard(browser, server)
    link = _create_and_start(dash, "P01", "perturbation-adapt")
    page = ctx.new_page()
    page.goto(link)
    clicked = _play(page)
    page.wait_for_selector("#message-text:text('complete')")
    log = server.station.log_path("P01")
    records = read_log(log)  # validates every record against the schema
    assert records[0]["kind"] == "header" and records[0]["participant"] == "P01"
    steps = _steps(log)
    assert len(steps) == len(set(steps)) > 0
    logged = [r["answers"] for r in records if r["kind"] == "questionnaire"]
    assert logged == clicked["likert"] and len(logged) == 7  # 6 between rounds, 1 after the tests
    post = [r for r in records if r["kind"] == "questionnaire"][-1]
    assert post["session"] == "post-experiment" and list(post["answers"]) == [
        "satisfied_test_1", "team_adapted", "teammate_useful_suggestions"]  # fmt: skip
    assert "The tests are over" in clicked["likert_titles"][-1]
    assert not any(r["timed_out"] for r in records if r["kind"] == "step")
    cmd = [sys.executable, "-m", "perturb_robot", "analyze", str(log)]
    out = subprocess.run([*cmd, "--json", str(tmp_path / "a.json")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "a.json").read_text())
    assert doc["participants"] == 1
    assert doc["conditions"]["perturbation-adapt"]["tests"]["test-1"]["rewards"]
    # The dashboard shows the finished session and offers its log.
    dash.wait_for_selector("tr[data-participant='P01'][data-state='complete']")
    assert dash.locator("tr[data-participant='P01'] a[href$='/log']").count() == 1
    ctx.close()


def _drop_connection(page, routes: list, blocked: dict) -> None:
    """Cut the page's state socket (as a network drop would) and hold it down; while it is down
    every control is disabled, keys send nothing and the page says it is reconnecting."""
    blocked["on"] = True
    for side in routes[-1]:  # the server's end too: the station sees the page go
        side.close()
    page.wait_for_selector("body[data-connection='down']")
    assert "reconnecting" in page.locator("#connection").inner_text()
    assert page.locator("#live-area[disabled]").count() == 1
    prompt = page.locator("body").get_attribute("data-prompt")
    visible = page.locator("#live-area button:visible, #live-area input:visible")
    assert visible.count() > 0
    assert all(visible.nth(i).is_disabled() for i in range(visible.count()))
    for key in ("y", "c", "Enter"):
        page.keyboard.press(key)
    page.wait_for_timeout(1500)  # at least one refused reconnect
    assert page.locator("body").get_attribute("data-prompt") == prompt
    blocked["on"] = False
    page.wait_for_selector("body[data-connection='up']", timeout=10_000)
    assert page.locator("#live-area[disabled]").count() == 0
    assert page.locator("#connection").inner_text() == "connected"
    # The keys sent nothing, and the station's countdown waited for the page: the same prompt.
    assert page.locator("body").get_attribute("data-prompt") == prompt


def test_reload_mid_round_loses_and_duplicates_nothing(browser, server):
    ctx, dash = _dashboard(browser, server)
    link = _create_and_start(dash, "P02")
    page = ctx.new_page()
    routes: list = []
    blocked = {"on": False}

    def route(ws) -> None:  # pass the state socket through, or refuse it while "down"
        if blocked["on"]:
            ws.close()
            return
        routes.append((ws, ws.connect_to_server()))

    page.route_web_socket(re.compile(r"/ws/p/"), route)
    page.goto(link)
    seen: set = set()
    _play(page, stop_after=4, seen=seen)  # the introduction and the first steps
    # an open prompt not yet answered (the last answered one stays on screen until the next comes)
    fresh = "seen => document.body.dataset.prompt && !seen.includes(document.body.dataset.prompt)"
    page.wait_for_function(fresh, arg=sorted(seen))
    page.wait_for_selector("#controls-respond:visible, #controls-initiate:visible, "
                           "#controls-choose:visible")  # fmt: skip
    _drop_connection(page, routes, blocked)
    steps_before = _steps(server.station.log_path("P02"))
    clicked = _play(page, reload_at=5, seen=seen)
    assert len(routes) >= 2 and _steps(server.station.log_path("P02"))[: len(steps_before)] == (
        steps_before
    )
    assert clicked["reloaded"]
    assert clicked["prompt_before_reload"] == clicked["prompt_after_reload"]
    steps = _steps(server.station.log_path("P02"))
    assert len(steps) == len(set(steps))
    by_round: dict = {}
    for s, r, k in steps:
        by_round.setdefault((s, r), []).append(k)
    for ks in by_round.values():
        assert ks == list(range(len(ks)))  # no gaps, no repeats
    ctx.close()


def test_two_participants_at_once(browser, server):
    ctx, dash = _dashboard(browser, server)
    links = [_create_and_start(dash, pid) for pid in ("P03", "P04")]
    conditions = {r["participant"]: r["condition"] for r in server.station.status()}
    assert conditions["P03"] != conditions["P04"]  # counterbalanced
    # 'p03' is 'P03' to a person (and one file on macOS/Windows): the create API refuses it.
    twin = dash.request.post(server.url + "/api/participants", data={"participant": "p03"},
                             headers={"Authorization": f"token {TOKEN}"})  # fmt: skip
    assert twin.status == 400
    error = twin.json()["error"]
    assert "'p03'" in error and "'P03'" in error and "letter case" in error
    assert "\n" not in error and not (server.station.log_dir / "p03.jsonl").exists()
    assert sorted(server.station.entries) == ["P03", "P04"]
    # One browser context (a window) each, as two participants at two screens.
    pages = [browser.new_context().new_page() for _ in links]
    for p, link in zip(pages, links, strict=True):
        p.goto(link)
    # Take turns: each page answers what is open now, then the other gets its turn.
    seen: list[set] = [set(), set()]
    done: set[int] = set()
    deadline = time.monotonic() + 240
    while len(done) < 2 and time.monotonic() < deadline:
        for i, p in enumerate(pages):
            if i in done:
                continue
            if p.locator("body").get_attribute("data-phase") == "done":
                done.add(i)
                continue
            _play(p, stop_after=3, seen=seen[i], patience=0.2)
    assert done == {0, 1}, "both participants finish"
    for pid in ("P03", "P04"):
        records = read_log(server.station.log_path(pid))
        assert records[0]["participant"] == pid
        ends = [r for r in records if r["kind"] == "round" and r["phase"] == "end"]
        assert ends[-1]["session"] == "test-1"
    ctx.close()


def test_live_table_view_delivers_frames(browser, tmp_path):
    server = Server(tmp_path / "logs", embodiment="tabletop")
    try:
        ctx, dash = _dashboard(browser, server)
        link = _create_and_start(dash, "P05")
        page = ctx.new_page()
        page.goto(link)
        _play(page, stop_after=4)  # the introduction, then the first practice steps (presses)
        page.wait_for_function("window.liveFrames > 5", timeout=120_000)
        entry = server.station.get("P05")
        assert entry.live is not None and entry.live.count > 5
        img = page.locator("#live")
        assert img.is_visible()
        # a frame decoded at the scene's width (0 while the next frame's bytes are loading)
        page.wait_for_function("document.getElementById('live').naturalWidth === 640",
                               timeout=30_000)  # fmt: skip
        assert page.evaluate("document.getElementById('live').naturalWidth") == 640
        fps = entry.live.fps()
        print(f"live view: {entry.live.count} frames rendered, {fps:.1f} fps in the last burst")
        server.station.stop("P05")
        ctx.close()
    finally:
        server.close()


def test_server_restart_resumes_from_the_log(browser, tmp_path):
    logs = tmp_path / "logs"
    first = Server(logs)
    ctx, dash = _dashboard(browser, first)
    link = _create_and_start(dash, "P06")
    page = ctx.new_page()
    page.goto(link)
    _play(page, stop_after=7)
    page.wait_for_timeout(300)
    before = _steps(first.station.log_path("P06"))
    assert before
    ctx.close()
    first.close()  # the station shuts down: the session stops where it was
    second = Server(logs)
    try:
        assert second.station.resume_unfinished() == ["P06"]
        ctx = browser.new_context()
        page = ctx.new_page()
        page.goto(second.url + link.split(first.url, 1)[-1])  # the same participant link
        _play(page)
        records = read_log(second.station.log_path("P06"))
        steps = [(r["session"], r["round"], r["step"]) for r in records if r["kind"] == "step"]
        assert steps[: len(before)] == before
        assert len(steps) == len(set(steps))
        starts = [(r["session"], r["round"]) for r in records
                  if r["kind"] == "round" and r["phase"] == "start"]  # fmt: skip
        assert len(starts) == len(set(starts)), "a round was started twice"
        assert records[-1]["kind"] in ("round", "questionnaire", "event")
        assert [r["kind"] for r in records].count("header") == 1
        ctx.close()
    finally:
        second.close()


def test_speech_in_the_page_is_heard_then_confirmed(pw, tmp_path):
    """Chromium's fake microphone plays a synthesized "I will take fire bravo"; the server hears
    it, the page shows "I heard", and only the participant's click makes it the answer."""
    from perturb_robot.hardware.speech.audio import write_wav
    from perturb_robot.hardware.speech.tts import synthesize

    if shutil.which("espeak-ng") is None:
        pytest.skip("espeak-ng (Debian) is not installed")
    wav = tmp_path / "say.wav"
    quiet = np.zeros(16_000, np.int16)  # a second of silence around it: utterances end
    write_wav(wav, np.concatenate([quiet, synthesize("I will take fire bravo"), quiet]))
    server = Server(tmp_path / "logs")
    try:
        b = pw.chromium.launch(
            executable_path=CHROMIUM,
            headless=True,
            args=[*ARGS, "--use-fake-ui-for-media-stream", "--use-fake-device-for-media-stream",
                  f"--use-file-for-fake-audio-capture={wav}"],
        )  # fmt: skip
        ctx = b.new_context(permissions=["microphone"])
        dash = ctx.new_page()
        dash.goto(f"{server.url}/?token={TOKEN}")
        dash.check("#speech")
        link = _create_and_start(dash, "S01")
        page = ctx.new_page()
        page.goto(link)
        page.click("#begin")
        page.click("#mic")
        page.wait_for_selector("#mic-state:text('listening')")
        used = None
        deadline = time.monotonic() + 120
        while used is None and time.monotonic() < deadline:
            page.wait_for_selector("body[data-kind='initiate'], body[data-kind='respond'], "
                                   "body[data-kind='choose']", timeout=60_000)  # fmt: skip
            kind = page.locator("body").get_attribute("data-kind")
            pid = page.locator("body").get_attribute("data-prompt")
            if kind == "respond":
                page.keyboard.press("y")
            else:
                page.wait_for_selector("#use-heard:visible", timeout=30_000)
                assert "bravo" in page.locator("#heard-text").inner_text().lower()
                page.click("#use-heard")
                used = (kind, pid)
            page.wait_for_function(f"document.body.dataset.prompt !== '{pid}'")
        assert used is not None
        server.station.stop("S01")
        b.close()
        steps = [r for r in read_log(server.station.log_path("S01")) if r["kind"] == "step"]
        spoken = [r for r in steps if r["joint_action"][0] == 1 and not r["timed_out"]]
        assert spoken, "the confirmed answer (B) reached the log"
    finally:
        server.close()


def test_a_hardware_session_with_the_page_as_its_tablet(browser, tmp_path):
    """``--embodiment hardware``: the board shows the fires and needs the person's press for
    their action; the page beside it decides and answers the questionnaire (never invented)."""
    from perturb_robot.hardware.emulator import Emulator

    emu = Emulator().start()
    logs = tmp_path / "logs"
    try:
        server = Server(logs, "hardware", board=emu.url,
                        press_hook=lambda fire: emu.press("H", fire))  # fmt: skip
        try:
            ctx, dash = _dashboard(browser, server)
            link = _create_and_start(dash, "H01")
            page = ctx.new_page()
            page.goto(link)
            clicked = _play(page)
            records = read_log(server.station.log_path("H01"))
            steps = [r for r in records if r["kind"] == "step"]
            assert steps
            for r in steps:
                pressed = r["embodiment"]["board"]["human_press_registered"]
                assert pressed is (None if r["joint_action"][0] == 5 else True)
            assert emu.lights == tuple(x if 1 <= x <= 3 else 0 for x in steps[-1]["next_state"])
            answers = [r["answers"] for r in records if r["kind"] == "questionnaire"]
            assert answers == clicked["likert"] and None not in answers[0].values()
            ctx.close()
        finally:
            server.close()
    finally:
        emu.stop()
