"""``perturb-robot hardware selftest`` and ``hear`` end to end: the emulator on a pty presses
the buttons the self-test asks for; a synthesized WAV is heard."""

from __future__ import annotations

import json
import shutil
import threading

import pytest

from perturb_robot.cli import main
from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.emulator import Emulator
from perturb_robot.hardware.selftest import STAGES, SelftestError, light_patterns, selftest


@pytest.fixture()
def board():
    emu = Emulator().start()
    yield emu
    emu.stop()


def test_light_patterns_cover_every_level_of_every_fire():
    pats = light_patterns()
    for fire in range(5):
        assert {p[fire] for p in pats} == {0, 1, 2, 3, 4}
    assert pats[-1] == (0, 0, 0, 0, 0)


def test_selftest_passes_against_the_emulator_pressing_on_prompt(board):
    order = []

    def prompt(msg: str) -> None:  # a person at the table: press what is asked
        who = "H" if "human" in msg else "R"
        fire = "ABCDE".index(msg.rsplit(" ", 1)[-1])
        order.append((who, fire))
        threading.Timer(0.05, board.press, (who, fire)).start()

    rep = selftest(board.url, prompt=prompt, button_timeout=3.0)
    assert rep["ok"], rep
    assert rep["handshake"]["proto"] == 2 and rep["handshake"]["nfires"] == 5
    assert (
        rep["handshake"]["protocol"] == 2 and rep["handshake"]["boot_id"] == f"{board.boot_id:04X}"
    )
    assert rep["stages"] == list(STAGES)
    assert rep["lights"]["mismatched"] == [] and rep["lights"]["patterns"] == len(light_patterns())
    assert len(order) == 10 and all(rep["buttons"].values())
    assert board.levels == (0, 0, 0, 0, 0)


def test_selftest_reports_a_missing_press(board, tmp_path, capsys):
    path = tmp_path / "st.json"
    rc = main(
        [
            "hardware",
            "selftest",
            "--port",
            board.url,
            "--button-timeout",
            "0.2",
            "--json",
            str(path),
        ]
    )
    assert rc == 1
    rep = json.loads(path.read_text())
    assert not rep["ok"] and not any(rep["buttons"].values())
    assert "self-test FAILED" in capsys.readouterr().out


def test_selftest_without_buttons_cli(board, capsys):
    assert main(["hardware", "selftest", "--port", board.url, "--no-buttons"]) == 0
    out = capsys.readouterr().out
    assert "protocol 2 negotiated" in out and "self-test passed" in out


def test_selftest_says_it_negotiated_version_1_with_an_old_board(tmp_path, capsys):
    path = tmp_path / "st.json"
    with Emulator(proto=1, fw_version="old-1") as old:
        argv = ["hardware", "selftest", "--port", old.url, "--no-buttons", "--json", str(path)]
        assert main(argv) == 0
    out = capsys.readouterr().out
    assert "protocol 1 negotiated (host speaks up to 2)" in out
    rep = json.loads(path.read_text())
    assert rep["handshake"]["protocol"] == 1 and rep["handshake"]["boot_id"] is None


def test_selftest_failure_carries_the_stage_and_the_report():
    with Emulator() as emu:
        emu.mute()
        with pytest.raises(SelftestError) as info:
            selftest(emu.url, buttons=False, handshake_s=0.5)
    err = info.value
    assert err.stage == "handshake" and err.report["failed"]["stage"] == "handshake"
    assert emu.url in str(err) and "\n" not in str(err) and "HELLO" in str(err)
    assert err.report["ok"] is False and err.report["stages"] == []


@pytest.mark.parametrize("value", [float("nan"), 0.0, -1.0, float("inf"), 1e6])
def test_bad_button_timeouts_are_refused(value):
    with pytest.raises(InvalidParameterError, match="button timeout"):
        selftest("/dev/nope", button_timeout=value)


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng (Debian) is not installed")
def test_hear_cli_on_a_synthesized_command(tmp_path, capsys):
    from perturb_robot.hardware.speech.audio import write_wav
    from perturb_robot.hardware.speech.recognizer import ADAPTED_MODEL
    from perturb_robot.hardware.speech.tts import synthesize

    wav = tmp_path / "cmd.wav"
    write_wav(wav, synthesize("you take fire bravo and I take fire delta"))
    out = tmp_path / "hear.json"
    assert main(["hear", str(wav), "--json", str(out)]) == 0
    (entry,) = json.loads(out.read_text())
    assert entry["command"] == {"kind": "suggest", "human": "D", "robot": "B"}
    own = tmp_path / "own.json"  # pocketsphinx's own acoustic model
    assert main(["hear", str(wav), "--acoustic-model", "none", "--json", str(own)]) == 0
    assert json.loads(own.read_text())[0]["command"] == entry["command"]
    capsys.readouterr()
    junk = tmp_path / "junk"
    junk.mkdir()
    for name in ("means", "variances"):
        (junk / name).write_text("junk\n")
    swapped = tmp_path / "swapped"
    swapped.mkdir()
    for name, other in (("means", "variances"), ("variances", "means")):
        (swapped / name).write_bytes((ADAPTED_MODEL / other).read_bytes())
    for bad, why in ((tmp_path, "means and variances"), (junk, "not a SphinxTrain"),
                     ("", "means and variances"), (swapped, "swapped")):  # fmt: skip
        out = tmp_path / "bad.json"
        assert main(["hear", str(wav), "--acoustic-model", str(bad), "--json", str(out)]) == 2
        err = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
        assert len(err) == 1 and why in err[0], err
        assert not out.exists()
