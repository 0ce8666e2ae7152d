"""The live view service: a bus subscriber (like the recorder) that draws a run in rerun's web
viewer, served from this process: the UAVs in 3D coloured by swarm, the swarms' end points, the
closest inter-swarm pair and its distance, sim time and tick rate (`zenswarm.analysis.live`).

It only reads (the run's `observer` principal) and publishes nothing on the bus, so the UAVs do
no work for it. rerun serves two local ports: the viewer's page (`web_port`, HTTP) and the gRPC
stream the page reads (`grpc_port`); the page is rerun's own wasm viewer, bundled in the
`rerun-sdk` wheel, so nothing is fetched from the internet. `rerun` is imported only here
(`pip install zenswarm[view]`).
"""

from __future__ import annotations

import math
import time
import urllib.parse
from dataclasses import dataclass
from typing import Any, Final

from zenswarm import keys
from zenswarm.access import Auth
from zenswarm.analysis.live import LiveScene, Picture
from zenswarm.lifecycle import ServiceError
from zenswarm.messages import Inbox, Stop

DRAW_HZ: Final = 2.0
"""Pictures logged per wall second at most (the newest state each time): a browser on a
software rasterizer keeps up, and a lockstep run at hundreds of ticks/s costs the view little."""
MEMORY_LIMIT: Final = "512MiB"
"""What rerun's gRPC server keeps for late viewers (the oldest data goes first)."""
UAV_RADIUS_UI: Final = 9.0
GOAL_RADIUS_UI: Final = 4.0
PAIR_RGB: Final = (40, 40, 40)


class ViewError(ServiceError):
    """rerun is not installed, or a port is taken: bad input (exit 2)."""

    exit_code = 2


@dataclass(frozen=True)
class ViewConfig:
    connect: str
    run_id: str
    auth: Auth | None
    web_port: int
    grpc_port: int


def grpc_uri(grpc_port: int) -> str:
    """The address of rerun's gRPC stream on this host (as `rerun.serve_grpc` returns it)."""
    return f"rerun+http://127.0.0.1:{grpc_port}/proxy"


def page_url(web_port: int, uri: str) -> str:
    """The address a browser on this host opens to see the run."""
    return f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(uri, safe='')}"


def _import_rerun() -> Any:
    try:
        import rerun
    except ImportError:
        raise ViewError("the live view needs rerun: pip install 'zenswarm[view]'") from None
    return rerun


def _blueprint(rr: Any) -> Any:
    rrb = rr.blueprint
    # the 3D view and the status line only: a time-series view re-reads its whole history every
    # frame, which starved a software-rasterized page on a loaded host (the plots are logged:
    # add a view of /plots in the viewer to see them)
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.TextDocumentView(origin="/status", name="run"),
            rrb.Spatial3DView(origin="/world", name="UAVs (coloured by swarm)"),
            row_shares=[1, 9],
        ),
        collapse_panels=True,
    )


def serve(cfg: ViewConfig) -> str:
    """Start rerun's gRPC stream and web viewer in this process; the page's address."""
    rr = _import_rerun()
    rr.init("zenswarm", recording_id=cfg.run_id, spawn=False)
    try:
        uri = rr.serve_grpc(
            grpc_port=cfg.grpc_port, default_blueprint=_blueprint(rr), server_memory_limit=MEMORY_LIMIT
        )
        rr.serve_web_viewer(web_port=cfg.web_port, open_browser=False, connect_to=uri)
    except Exception as exc:  # noqa: BLE001 (rerun raises its own types; one line for the user)
        raise ViewError(f"cannot serve the view on ports {cfg.web_port}/{cfg.grpc_port}: {exc}") from None
    rr.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for path, name in (("closest_inter_swarm_m", "closest inter-swarm [m]"), ("ticks_per_s", "ticks/s")):
        rr.log(f"plots/{path}", rr.SeriesLines(colors=[PAIR_RGB], names=[name]), static=True)
    return page_url(cfg.web_port, uri)


def tint(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    """A swarm colour halfway to white: its end point, told apart from its UAVs."""
    r, g, b = rgb
    return ((r + 255) // 2, (g + 255) // 2, (b + 255) // 2)


def draw(rr: Any, pic: Picture) -> None:
    """Log one picture at its tick."""
    rr.set_time("tick", sequence=pic.tick)
    rr.set_time("sim_time", duration=pic.t)
    flat = rr.components.PointShading.Flat
    rr.log(
        "world/uavs",
        rr.Points3D(
            pic.positions,
            colors=pic.colours,
            radii=rr.Radius.ui_points(UAV_RADIUS_UI),
            labels=pic.ids,
            show_labels=False,
            point_shading=flat,
        ),
    )
    colours = dict(zip(pic.swarms, pic.colours, strict=True))
    goals = sorted(pic.goals)
    rr.log(
        "world/goals",
        rr.Points3D(
            [pic.goals[s] for s in goals],
            colors=[tint(colours[s]) for s in goals],
            radii=rr.Radius.ui_points(GOAL_RADIUS_UI),
            labels=[f"end of {s}" for s in goals],
            point_shading=flat,
        ),
    )
    c = pic.closest
    if c is None:
        rr.log("world/closest", rr.Clear(recursive=False))
    else:
        # (no label in 3D: its box would hide the UAVs it names; the status line names the pair)
        rr.log("world/closest", rr.LineStrips3D([[c.pos_a, c.pos_b]], colors=[PAIR_RGB]))
        rr.log("plots/closest_inter_swarm_m", rr.Scalars(c.distance_m))
    if pic.tick_rate is not None:
        rr.log("plots/ticks_per_s", rr.Scalars(pic.tick_rate))
    rr.log("status", rr.TextDocument(pic.status()))


async def view_run(cfg: ViewConfig) -> int:
    """Serve the view and draw the run as it flies, until stopped (SIGTERM, Ctrl-C)."""
    from zenswarm.bus import Bus

    url = serve(cfg)
    rr = _import_rerun()
    print(f"view: open {url}", flush=True)
    inbox = Inbox(cfg.run_id)
    scene = LiveScene()
    async with Bus(cfg.connect, auth=cfg.auth) as bus:
        sub = bus.subscribe(f"{keys.run_root(cfg.run_id)}/**")
        dirty, drawn_at = False, -math.inf
        while True:
            wait = None if not dirty else max(0.0, drawn_at + 1.0 / DRAW_HZ - time.monotonic())
            try:
                batch = await sub.batch(wait)
            except TimeoutError:
                batch = []
            now = time.monotonic()
            for sample in batch:
                msg = inbox.accept(sample.key, sample.payload)
                if msg is not None:
                    dirty |= scene.add(msg, now)
                    if isinstance(msg, Stop):
                        print(f"view: the run stopped at tick {msg.tick} ({msg.reason})", flush=True)
            if dirty and now - drawn_at >= 1.0 / DRAW_HZ:
                draw(rr, scene.picture())
                dirty, drawn_at = False, now
