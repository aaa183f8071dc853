"""Write the README's result lines from result files — never by hand.

The README marks each generated block::

    <!-- results:KIND FILE -->
    ...generated lines...
    <!-- /results -->

where KIND is ``reproduce`` (a ``reproduce.json``), ``bench`` (``bench --json``) or ``sweep``
(``sweep-comm --json``) and FILE is relative to the repository root. ``python
scripts/readme_results.py`` rewrites every block from its file; ``--check`` only reports blocks that
differ (exit 1), which the test suite runs.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(
    r"(<!-- results:(?P<kind>\w+) (?P<file>\S+) -->\n)(?P<body>.*?)(<!-- /results -->)", re.S
)


def render_bench(doc: dict) -> str:
    from perturb_robot.experiments.bench import format_seconds as _seconds

    rows = [
        "| name | wall (median) | CPU | paper | target | meets | load |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in doc["results"]:
        ok = {None: "report", True: "yes", False: "**no**"}[r["meets_target"]]
        target = "—" if r["target_seconds"] is None else f"≤ {_seconds(r['target_seconds'])}"
        note = r.get("paper_note") or ""
        paper = _seconds(r["paper_seconds"]) if r["paper_seconds"] is not None else ""
        paper = f"{paper} ({note})" if paper and note else (paper or note or "—")
        cpu = _seconds(r.get("cpu_seconds"))
        load = "—" if r.get("load") is None else f"{r['load']:.1f}"
        rows.append(
            f"| `{r['name']}` | {_seconds(r['seconds'])} (of {r['repeats']}) | {cpu} | {paper} | "
            f"{target} | {ok} | {load} |"
        )
    m = doc.get("machine", {})
    rows.append("")
    text = (f"Measured on {m.get('cpus', '?')} cores, numpy {m.get('numpy', '?')}, "
            f"numba {m.get('numba', '?')}")  # fmt: skip
    c = doc.get("compile")
    if c:
        text += (f"; first process (empty kernel cache) {c['cold']['process_seconds']:.1f} s, "
                 f"later ones {c['warm']['process_seconds']:.1f} s")  # fmt: skip
    rows.append(text + ".")
    return "\n".join(rows)


def render_reproduce(doc: dict) -> str:
    from perturb_robot.experiments.reproduce import _claims

    lines = []
    for domain, res in doc["domains"].items():
        cfg = res["config"]
        lines.append(
            f"- **{domain}** ({cfg['runs']} runs × {len(res['tasks'])} test tasks, "
            f"{doc['profile']} profile, seed {doc['seed']}):"
        )
        for claim, got, ok in _claims(domain, res, doc["domains"]):
            lines.append(f"  - {claim}: {got} — {'holds' if ok else '**does not hold**'}")
        matches = res.get("summary", {}).get("rbdist_matches_prql_best")
        if matches:  # what RBDist's choice is, beside PRQL's best source prior
            per = ", ".join(f"{m['matches']}/{m['choices']} at {h} hidden"
                            for h, m in matches.items())  # fmt: skip
            n = len(res.get("sources", [])) or None
            chance = f" (chance: 1/{n})" if n else ""
            lines.append(f"  - PRQL-RBDist's source is the one PRQL does best with, runs × tasks: "
                         f"{per}{chance}")  # fmt: skip
    lines.append(f"\nWhole run: {doc['seconds']:.0f} s on this machine.")
    return "\n".join(lines)


#: §6.2.1's robot-vs-human counts (Tables 1 and 2).
SWEEP_PAPER = {"random": "8/10", "rational": "4/10"}


def render_sweep(doc: dict) -> str:
    """§6.2.1 per partner: robot vs human control with its SE and 2-SE split, and the CV."""
    lines = []
    for d in doc.get("partners", [doc]):
        cfg, rh = d["config"], d.get("robot_vs_human")
        head = (f"- **{d['partner']} partner** ({cfg['runs']} runs × {len(d['tasks'])} tasks, "
                f"initial states {cfg.get('initial', 'single')}, seed {cfg['seed']}):")  # fmt: skip
        lines.append(head)
        if rh:
            lines.append(
                f"  - robot control (0, 0) ≥ human control (10, 10) on {rh['k']}/{rh['n']} tasks "
                f"(SE {rh['k_se']:.1f}; at {rh['margin_se']:g} SE: {rh['wins']} wins, "
                f"{rh['ties']} ties, {rh['losses']} losses)"
                + (f"; paper {SWEEP_PAPER[d['partner']]}" if d["partner"] in SWEEP_PAPER else "")
            )
        if d.get("cv") is not None:
            lines.append(
                f"  - coefficient of variation across the 16 conditions: {100 * d['cv']:.1f} % "
                f"(SE {100 * d['cv_se']:.1f} %; paper 7.4 %)"
            )
    return "\n".join(lines)


RENDER: dict[str, Callable[[dict], str]] = {
    "bench": render_bench,
    "reproduce": render_reproduce,
    "sweep": render_sweep,
}


def regenerate(text: str, root: Path = ROOT) -> tuple[str, list[str]]:
    """The README with every block rewritten, and the names of the blocks that changed."""
    changed: list[str] = []

    def sub(m: re.Match) -> str:
        kind, file = m["kind"], m["file"]
        if kind not in RENDER:
            raise SystemExit(
                f"readme_results: unknown block kind {kind!r}: expected {list(RENDER)}"
            )
        path = root / file
        if not path.is_file():
            raise SystemExit(f"readme_results: {file} (block {kind}) does not exist")
        body = RENDER[kind](json.loads(path.read_text())) + "\n"
        if body != m["body"]:
            changed.append(f"{kind} {file}")
        return m.group(1) + body + m.group(5)

    return BLOCK.sub(sub, text), changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="report stale blocks, change nothing")
    ap.add_argument("--readme", default=str(ROOT / "README.md"))
    args = ap.parse_args(argv)
    readme = Path(args.readme)
    new, changed = regenerate(readme.read_text(), readme.resolve().parent)
    if args.check:
        for c in changed:
            print(f"stale README block: {c} (run python scripts/readme_results.py)")
        return 1 if changed else 0
    if changed:
        readme.write_text(new)
    print(f"{len(changed)} block(s) rewritten" if changed else "README results are current")
    return 0


if __name__ == "__main__":
    sys.exit(main())
