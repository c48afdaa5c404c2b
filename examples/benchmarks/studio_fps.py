"""Studio frame rate while smearing: frames per wall second of the live session, and over a WebSocket.

    python examples/benchmarks/studio_fps.py [--device auto] [--particles N] [--view PX]
                                             [--seconds S] [--max-fps F] [--no-websocket] [--json OUT]

The sand is an even layer (``studio.scene.sand_layer``) of about N particles on a PX × PX
picture, streamed at PX × PX; a hand smears it the whole time (a zigzag drag played out at the
studio's finger speed).  Row ``session``: the session loop alone (MPM steps, the frame renders
between solver batches, JPEG encoding), counting the frames it hands to the server.  Row
``websocket``: the same through the real server, counting frames a client receives.  Defaults:
200k particles at 256 × 256 on a GPU, 20k at 128 × 128 on the CPU, 20 s each.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import threading
import time

import numpy as np

from sandwarp.studio.protocol import parse_message
from sandwarp.studio.scene import sand_layer
from sandwarp.studio.session import Session
from sandwarp.warp_bridge import resolve_device


def zigzag(size: int, passes: int = 400) -> list[list[float]]:
    """A drag back and forth across the middle half of a size × size picture, px."""
    lo, hi = 0.2 * size, 0.8 * size
    ys = np.linspace(lo, hi, 9)
    pts = []
    for k in range(passes):
        y = float(ys[k % len(ys)])
        pts += [[lo, y], [hi, y]] if k % 2 == 0 else [[hi, y], [lo, y]]
    return pts


def start_smearing(session: Session, size: int) -> None:
    """Put the hand down and queue a long drag (messages as the page sends them)."""
    path = zigzag(size)
    msgs = [{"op": "pointer", "phase": "down", "tool": "smear", "points": [path[0]], "radius": 0.05 * size,
             "strength": 0.8}]
    msgs += [{"op": "pointer", "phase": "move", "points": path[i:i + 256]} for i in range(1, len(path), 256)]
    for m in msgs:
        session.submit(parse_message(json.dumps(m), session.limits))


def make_session(particles: int, view: int, device: str, max_fps: float, out: str) -> Session:
    sand = sand_layer((view, view), budget=particles)
    return Session(sand, out, device=device, max_fps=max_fps)


def warm_up(session: Session) -> None:
    """Compile the kernels and run one tick, so the timing sees neither."""
    session.run_tick()


def bench_session(session: Session, seconds: float, view: int) -> dict:
    frames = []
    session.listeners.append((lambda f: frames.append(len(f)), lambda m: None))
    start_smearing(session, view)
    t_sim0, steps0, w0 = session.time, session.solver.steps, time.perf_counter()
    while time.perf_counter() - w0 < seconds:
        session.step()
    wall = time.perf_counter() - w0
    return row("session", session, len(frames), wall, session.time - t_sim0, session.solver.steps - steps0,
               float(np.mean(frames)) if frames else 0.0)


def bench_websocket(session: Session, seconds: float, view: int) -> dict:
    import aiohttp

    from sandwarp.studio.server import serve

    result = {}

    async def main():
        stop, ready = asyncio.Event(), asyncio.get_running_loop().create_future()
        task = asyncio.create_task(serve(session, "127.0.0.1", 0, ready=lambda a, u, p: ready.set_result(p), stop=stop))
        port = await ready
        base = f"http://127.0.0.1:{port}"
        async with aiohttp.ClientSession() as http, http.ws_connect(base + "/ws", origin=base) as ws:
            start_smearing(session, view)
            n, size, t_sim0, steps0 = 0, 0, session.time, session.solver.steps
            w0 = time.perf_counter()
            while time.perf_counter() - w0 < seconds:
                msg = await ws.receive(timeout=60)
                if msg.type == aiohttp.WSMsgType.BINARY:
                    n, size = n + 1, size + len(msg.data)
            result.update(frames=n, wall=time.perf_counter() - w0, sim=session.time - t_sim0,
                          steps=session.solver.steps - steps0, size=size / max(n, 1))
        stop.set()
        await task

    asyncio.run(main())
    return row("websocket", session, result["frames"], result["wall"], result["sim"], result["steps"], result["size"])


def row(mode, session, frames, wall, sim, steps, frame_bytes) -> dict:
    return {"mode": mode, "device": session.device, "particles": session.solver.n_active,
            "view": list(session.view_size), "frames": frames, "wall_s": round(wall, 3),
            "frames_per_s": frames / wall, "sim_s_per_wall_s": sim / wall, "steps_per_s": steps / wall,
            "frame_kib": frame_bytes / 1024, "threads": threading.active_count()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--particles", type=int, default=None, help="default 200k on a GPU, 20k on the CPU")
    ap.add_argument("--view", type=int, default=None, help="picture and view side, px (default 256 GPU, 128 CPU)")
    ap.add_argument("--seconds", type=float, default=20.0, help="wall seconds timed per row")
    ap.add_argument("--max-fps", type=float, default=60.0, help="the session's frame cap")
    ap.add_argument("--no-websocket", action="store_true", help="time the session loop only")
    ap.add_argument("--json", default=None, help="write the rows as JSON here")
    args = ap.parse_args(argv)
    device = resolve_device(args.device)
    gpu = device.startswith("cuda")
    particles = args.particles or (200_000 if gpu else 20_000)
    view = args.view or (256 if gpu else 128)
    print(f"device: {device}", file=sys.stderr)
    rows = []
    modes = [bench_session] + ([] if args.no_websocket else [bench_websocket])
    print(f"{'mode':>10} {'particles':>9} {'view':>9} {'frames/s':>9} {'sim s/s':>8} {'steps/s':>8} {'KiB/frame':>9}")
    for bench in modes:
        with tempfile.TemporaryDirectory() as out:
            session = make_session(particles, view, device, args.max_fps, out)
            warm_up(session)
            r = bench(session, args.seconds, view)
            session.stop()
        rows.append(r)
        print(f"{r['mode']:>10} {r['particles']:>9} {'x'.join(map(str, r['view'])):>9} {r['frames_per_s']:>9.1f} "
              f"{r['sim_s_per_wall_s']:>8.4f} {r['steps_per_s']:>8.1f} {r['frame_kib']:>9.1f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
