"""Study-station benchmarks, registered into ``perturb-robot bench`` (the CLI imports this lazily):
the live table view's frame — the table rendered on the server without shadows and JPEG-encoded
for the page — against the issue's 10 frames per second."""

from __future__ import annotations

from perturb_robot.experiments.bench import CASES, BenchCase, register

FRAMES = 24  # one simulated second of a press at the table's 24 fps


def _live_frames(ctx):
    import perturb_robot.tabletop  # noqa: F401  (headless GL choice)
    from perturb_robot.tabletop.render import SceneRenderer
    from perturb_robot.tabletop.table import FireTable
    from perturb_robot.web.live import LiveFrames

    table = FireTable()
    renderer = SceneRenderer(table.scene.model, "overview", shadows=False)
    live = LiveFrames()

    def run():
        for _ in range(FRAMES):
            live.push(renderer.frame(table.scene.data))
        return {"bench_metrics": {"frames": FRAMES, "jpeg_bytes": len(live.latest()[1] or b"")}}

    return run


def register_all() -> None:
    if "web_live_view_24_frames" in CASES:
        return
    register(
        BenchCase(
            "web_live_view_24_frames",
            "live table view: 24 frames rendered (640×480, no shadows) and JPEG-encoded",
            _live_frames,
            target_seconds=FRAMES / 10,  # >= 10 frames per second
            repeats=3,
        )
    )
