"""The live view: what it shows (pure), its flags, and a real launch with `--view` loaded in
headless Chromium (Debian's package, installed by the `chromium` fixture when missing and root),
whose screenshot must show every swarm's colour where the UAVs are drawn."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, child_env
from zenswarm.analysis.live import SWARM_RGB, LiveScene, closest_inter_swarm, swarm_colours
from zenswarm.messages import SCHEMA_VERSION, Left, Tick, UavState

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
]  # fmt: skip
"""Headless as root with no GPU and no network: WebGL through SwiftShader (rerun's viewer draws
with WebGL2 when there is no WebGPU)."""


def st(uav: str, swarm: str, pos: tuple[float, float, float], tick: int = 1) -> UavState:
    return UavState(SCHEMA_VERSION, "r", uav, tick, tick, tick / 10, swarm, "quadrotor", pos,
                    (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # fmt: skip


def test_the_closest_pair_is_of_different_swarms() -> None:
    states = [
        st("a1", "A", (0, 0, 0)),
        st("a2", "A", (1, 0, 0)),
        st("b1", "B", (10, 0, 0)),
        st("c1", "C", (2, 6, 0)),
    ]
    c = closest_inter_swarm(states)
    assert c is not None and (c.a, c.b, c.distance_m) == ("a2", "c1", pytest.approx(math.hypot(1, 6)))
    assert closest_inter_swarm(states[:2]) is None


def test_colours_follow_the_figures_by_sorted_label() -> None:
    assert swarm_colours(["B", "A", "B"]) == {"A": SWARM_RGB[0], "B": SWARM_RGB[1]}


def test_the_scene_keeps_the_newest_state_drops_who_left_and_measures_the_tick_rate() -> None:
    scene = LiveScene()
    assert scene.add(st("a1", "A", (0, 0, 0), tick=2), 0.0)
    assert not scene.add(st("a1", "A", (9, 9, 9), tick=1), 0.0)  # older: ignored
    assert scene.add(st("b1", "B", (3, 4, 0), tick=2), 0.0)
    for k in range(5):
        scene.add(Tick(SCHEMA_VERSION, "r", "clock", k, k, k / 10, "lockstep", 2), 0.25 * k)
    pic = scene.picture()
    assert pic.ids == ["a1", "b1"] and pic.positions[0] == (0, 0, 0)
    assert pic.closest is not None and pic.closest.distance_m == 5.0
    assert pic.tick_rate == pytest.approx(4.0)
    assert "5.00 m" in pic.status() and "4.0 ticks/s" in pic.status()
    assert scene.add(Left(SCHEMA_VERSION, "r", "b1", 3, 3, 0.3, "B", "arrived"), 1.0)
    assert scene.picture().ids == ["a1"] and scene.picture().closest is None


@pytest.mark.parametrize(
    ("flags", "says"),
    [
        (["--view-port", "0"], "--view-port: 0 is not in 1..65535"),
        (["--view-port", "9000", "--view-grpc-port", "9000"], "must differ"),
    ],
)
def test_bad_view_flags_are_one_line_and_exit_2(flags: list[str], says: str, tmp_path: Path) -> None:
    for cmd in (
        ["view", "--connect", "tcp/127.0.0.1:9", "--run-id", "r", "--insecure", *flags],
        ["launch", str(ROOT / "scenarios" / "t1.toml"), "--out", str(tmp_path), "--view", *flags],
    ):
        result = subprocess.run([sys.executable, "-m", "zenswarm.cli", *cmd], env=child_env(),
                                capture_output=True, text=True, timeout=60)  # fmt: skip
        assert result.returncode == 2 and result.stderr.count("\n") == 1 and says in result.stderr, (
            result.stderr
        )


# -- in the browser -------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def chromium() -> str:
    """Debian's chromium, installed with apt when it is missing and we are root (CI on a clean
    clone); skipped otherwise."""
    if not os.access(CHROMIUM, os.X_OK):
        if os.geteuid() != 0 or shutil.which("apt-get") is None:
            pytest.skip("needs Debian's chromium (apt-get install chromium) or root to install it")
        apt = ["apt-get", "-o", "DPkg::Lock::Timeout=600"]
        subprocess.run([*apt, "update", "-q"], check=True, capture_output=True, timeout=600)
        subprocess.run([*apt, "install", "-y", "--no-install-recommends", "chromium"],
                       check=True, capture_output=True, timeout=900)  # fmt: skip
    return CHROMIUM


def swarm_pixels(png: Path, rgb: tuple[int, int, int], tolerance: int = 10) -> int:
    """Pixels of colour `rgb` (each channel within `tolerance`) in the 3D view: the page below its
    top bar and status line, above the time line."""
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB")).astype(np.int16)
    h, w, _ = img.shape
    view = img[int(0.15 * h) : int(0.95 * h), :w]
    return int(np.all(np.abs(view - np.array(rgb, dtype=np.int16)) <= tolerance, axis=-1).sum())


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.fixture
def live_launch(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], str, Path]]:
    """A realtime launch of paper-4 (three swarms, 9 UAV processes, authentication on) with
    `--view`; yields it, the page address it printed, and its output folder; interrupted after."""
    out = tmp_path / "run"
    web, grpc = free_port(), free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "zenswarm.cli", "launch", str(ROOT / "scenarios" / "paper-4.toml"),
         "--out", str(out), "--no-plots", "--mode", "realtime", "--rate", "1",
         "--view", "--view-port", str(web), "--view-grpc-port", str(grpc)],
        env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        url = ""
        for line in proc.stdout:
            if line.startswith("live view: "):
                url = line.removeprefix("live view: ").strip()
                break
        assert url.startswith(f"http://127.0.0.1:{web}/?url="), url
        yield proc, url, out
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


@pytest.mark.zenoh
@pytest.mark.slow
def test_a_launch_with_view_draws_every_swarm_in_headless_chromium(
    chromium: str, live_launch: tuple[subprocess.Popen[str], str, Path], tmp_path: Path
) -> None:
    from playwright.sync_api import TimeoutError as PlaywrightTimeout
    from playwright.sync_api import sync_playwright

    proc, url, out = live_launch
    import json

    view_pid = json.loads((out / "pids.json").read_text())["view"]
    cmdline = Path(f"/proc/{view_pid}/cmdline").read_bytes().split(b"\0")
    assert cmdline[cmdline.index(b"--credentials") + 1].endswith(b"/observer.json")  # read-only
    shot = tmp_path / "view.png"
    colours = [SWARM_RGB[n] for n in range(3)]  # swarms A, B, C
    unused = SWARM_RGB[3]
    counts: list[int] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1024, "height": 640})
            log = out / "logs" / "view.log"
            wait_until = time.monotonic() + 60
            while not (log.is_file() and "view: open http://" in log.read_text()):
                assert time.monotonic() < wait_until and proc.poll() is None, "the view never served"
                time.sleep(0.2)  # polling the view's log for a condition: it serves
            page.goto(url)
            deadline = time.monotonic() + 240  # the wasm viewer compiles on a software rasterizer
            while time.monotonic() < deadline:
                if proc.poll() is not None:  # the run is over: judge the last screenshot
                    break
                try:
                    page.screenshot(path=str(shot), timeout=30_000)
                except PlaywrightTimeout:  # no frame came (the viewer catching up on a busy host)
                    continue
                counts = [swarm_pixels(shot, c) for c in colours]
                if min(counts) >= 100:
                    break
                time.sleep(2)  # polling the page for a condition: the UAVs drawn
        finally:
            browser.close()
    assert counts and min(counts) >= 100, f"swarm colour pixels {counts} in {shot}"
    assert swarm_pixels(shot, unused) < 20  # the count tells colours apart
