"""A saved Meshcat replay opens in headless Chromium, shows a rendered scene with the planner's
overlays, and stays light (at most 5 MB for 60 s)."""

import json
import os
import shutil
import subprocess

import cv2
import numpy as np
import pytest

from hrc_planner.sim.commands import StartLocalMeshcat
from hrc_planner.sim.replay import CompactReplayHtml, ReduceKeyframes, ReplayAnimationBytes
from hrc_planner.sim.run import Simulate
from hrc_planner.sim.scenario import LoadScenario

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DURATION = 2.0  # long enough for the operator to walk and reach and the arm to move
MAX_BYTES_60S = 5_000_000


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay")
    scenario = LoadScenario()
    metrics = Simulate(
        scenario, duration=DURATION, meshcat=StartLocalMeshcat(), record_html=out / "replay.html", progress=False
    )
    return out, metrics


def _Chromium(out, url, *flags) -> str:
    """Runs headless Chromium on `url` and returns its stdout. It now and then hangs on exit
    after its work is done: each attempt has a fresh profile and a bound of its own; a hang is
    tried again (a written screenshot or a dumped page counts), a failure is not."""
    if CHROMIUM is None:
        pytest.fail("Debian's chromium is missing; `make test` installs it")
    shot = next((f.split("=", 1)[1] for f in flags if f.startswith("--screenshot=")), None)
    for _ in range(4):
        profile = out / f"profile{len(list(out.glob('profile*')))}"
        cmd = [
            CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
            "--use-angle=swiftshader", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run", "--disable-dev-shm-usage", f"--user-data-dir={profile}",
            "--window-size=800,600", "--virtual-time-budget=8000", "--timeout=60000", *flags, url,
        ]  # fmt: skip
        try:
            return subprocess.run(cmd, check=True, timeout=90, capture_output=True).stdout.decode(errors="replace")
        except subprocess.TimeoutExpired as e:
            stdout = (e.stdout or b"").decode(errors="replace")
            written = shot is not None and os.path.exists(shot) and os.path.getsize(shot) > 0
            if written or (shot is None and "</title>" in stdout):
                return stdout
    pytest.fail("headless Chromium did not finish in four attempts")


def test_replay_is_self_contained_html(replay):
    out, metrics = replay
    html = (out / "replay.html").read_text()
    assert metrics.replay == str(out / "replay.html")
    assert html.lstrip().lower().startswith("<!doctype html") or "<html" in html[:500].lower()
    # Self-contained: no script is fetched from a server.
    assert "localhost:" not in html and "<script src=\"http" not in html
    assert "animation" in html.lower()


def test_replay_size_is_reported_and_bounded(replay):
    out, metrics = replay
    html = (out / "replay.html").read_text()
    assert metrics.replay_bytes == (out / "replay.html").stat().st_size
    # What does not grow with the run (viewer, geometry) plus the animation scaled to 60 s.
    animation = ReplayAnimationBytes(html)
    assert 0 < animation < metrics.replay_bytes
    assert metrics.replay_bytes - animation + animation * 60.0 / DURATION <= MAX_BYTES_60S


def test_no_replay_no_size():
    metrics = Simulate(LoadScenario(scenario_text="{mushrooms: {count: 2}}"), duration=0.04, progress=False)
    assert metrics.replay is None and metrics.replay_bytes is None


def test_kept_keyframes_reproduce_every_sample_within_tolerance():
    rng = np.random.default_rng(0)
    t = np.arange(400.0)
    still = np.tile([0.3, -0.2, 1.0], (400, 1))
    smooth = np.stack([np.sin(t / 40), np.cos(t / 55), 0.01 * t], axis=1)
    jumps = np.repeat(rng.uniform(-1, 1, (40, 3)), 10, axis=0)
    for values in (still, smooth, jumps, smooth + jumps):
        kept = ReduceKeyframes(t, values, quaternion=False, tol=1e-3)
        assert kept[0] == 0 and kept[-1] == len(t) - 1 and np.all(np.diff(kept) > 0)
        rebuilt = np.stack([np.interp(t, t[kept], values[kept, d]) for d in range(3)], axis=1)
        assert np.abs(rebuilt - values).max() <= 1e-3 + 1e-12
    assert len(ReduceKeyframes(t, still, False, 1e-3)) == 2
    # Rotations: a steady turn needs its two ends only, a turn that reverses its middle too.
    angle = np.concatenate([np.linspace(0, 1, 200), np.linspace(1, 0, 200)])
    q = np.stack([np.zeros(400), np.zeros(400), np.sin(angle / 2), np.cos(angle / 2)], axis=1)
    assert list(ReduceKeyframes(t[:200], q[:200], True, np.radians(0.5))) == [0, 199]
    kept = ReduceKeyframes(t, q, True, np.radians(0.5))
    assert len(kept) == 3 and angle[kept[1]] == 1.0


def test_compacting_leaves_other_messages_alone():
    page = '<script>fetch("data:application/octet-binary;base64,AAAA")</script>'
    assert CompactReplayHtml(page) == page


# Heavy and load-sensitive: with both cores busy, headless Chromium's software GL wrote no
# screenshot in four 90 s attempts (reproduced with two busy loops beside it; it takes 30 s on
# a quiet machine). The overlays and the animation are checked in the default run by the DOM
# probe below; the pixels with `make test-slow`.
@pytest.mark.slow
def test_chromium_renders_the_replay(replay):
    out, _ = replay
    shot = out / "shot.png"
    _Chromium(out, (out / "replay.html").as_uri(), f"--screenshot={shot}")
    image = cv2.imread(str(shot))
    assert image is not None and image.shape[:2] == (600, 800)
    # A blank page is one flat colour; the rendered workcell has many colours and edges.
    colours = np.unique((image // 8).reshape(-1, 3), axis=0)
    assert len(colours) > 50, len(colours)
    edges = cv2.Canny(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), 50, 150)
    assert edges.mean() > 1.0, edges.mean()


PROBE = """<script>
setTimeout(() => {
  const find = (p) => { try { return viewer.scene_tree.find(p.split("/")).object !== null; } catch (e) { return false; } };
  const a = viewer.animator;
  document.title = JSON.stringify({
    duration: a.duration, actions: a.actions.length,
    predicted_hand: find("overlay/predicted_hand/0"), plan: find("overlay/plan/0"), grasp: find("overlay/grasp/x"),
  });
}, 4000);
</script></body>"""


def test_the_replay_animates_the_overlays_in_chromium(replay):
    out, _ = replay
    probe = out / "probe.html"
    probe.write_text((out / "replay.html").read_text().replace("</body>", PROBE))
    dom = _Chromium(out, probe.as_uri(), "--dump-dom")
    title = dom[dom.index("<title>") + 7: dom.index("</title>")]
    seen = json.loads(title.replace("&quot;", '"'))
    assert seen["predicted_hand"] and seen["plan"] and seen["grasp"], seen
    assert seen["actions"] > 20 and abs(seen["duration"] - DURATION) < 0.1, seen
