"""The README's result lines are generated from committed result files by
``scripts/readme_results.py``; a hand edit, or a result file changed without regenerating, fails."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location(
        "readme_results", ROOT / "scripts/readme_results.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_blocks_match_their_result_files():
    mod = _script()
    text = (ROOT / "README.md").read_text()
    assert "<!-- results:" in text, "the README has no generated result block"
    _, changed = mod.regenerate(text)
    assert not changed, f"stale README blocks {changed}: run python scripts/readme_results.py"


def test_a_hand_edit_is_caught(tmp_path):
    mod = _script()
    (tmp_path / "b.json").write_text(
        json.dumps(
            {
                "results": [
                    {"name": "x", "seconds": 0.5, "repeats": 5, "paper_seconds": 2.0,
                     "paper_note": None, "target_seconds": 1.0, "meets_target": True}
                ],
                "machine": {"cpus": 2},
            }
        )
    )  # fmt: skip
    good = mod.RENDER["bench"](json.loads((tmp_path / "b.json").read_text()))
    assert "500.0 ms" in good and "≤ 1.00 s" in good and "2.00 s" in good
    text = f"a\n<!-- results:bench b.json -->\n{good}\n<!-- /results -->\nz\n"
    assert mod.regenerate(text, tmp_path)[1] == []
    edited = text.replace("500.0 ms", "50.0 ms")
    new, changed = mod.regenerate(edited, tmp_path)
    assert changed == ["bench b.json"] and new == text
