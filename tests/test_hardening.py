"""Issue 16, hardening: every cause found by the hostile probe has a test here that failed before its fix.

No code from data files (the studio's token), no silent deletion (studio --out), one validator per
file format with sizes checked from the headers, JSON with limits, bounded memory and disk, and one
``Error:`` line (exit 1) instead of a traceback.
"""

import asyncio
import io
import json
import time
import zipfile

import aiohttp
import numpy as np
import pytest
from PIL import Image

from cli_helpers import run_cli, start_sandwarp
from sandwarp.errors import SandwarpError
from sandwarp.physics.particles import load_particles, save_particles
from sandwarp.strokes import load_strokes, save_strokes
from test_inputs import png_header_only
from test_lift import make_strokes
from test_studio import _is, _receive_until, command, small_sand

# ----------------------------------------------------------------------------------- helpers


def error_line(err: str) -> str:
    """The one ``Error:`` line of a refused command (no traceback)."""
    assert "Traceback" not in err, err
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert lines and lines[-1].startswith("Error: "), err
    assert sum(line.startswith("Error: ") for line in lines) == 1, err
    return lines[-1]


def refused(capsys, argv, *words):
    """Run ``sandwarp ARGV``; assert exit 1 with one Error line containing ``words``."""
    code, _out, err = run_cli(argv, capsys)
    line = error_line(err)
    assert code == 1, (code, err)
    for w in words:
        assert w in line, line
    return line


def npy_bytes(array) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asanyarray(array), allow_pickle=True)
    return buf.getvalue()


def header_only(shape, descr="<f4") -> bytes:
    """A .npy member that declares ``shape`` but holds (almost) no data."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": tuple(shape)})
    return buf.getvalue() + b"\0" * 64


def write_npz(path, arrays: dict, raw: dict | None = None) -> None:
    """An .npz of ``arrays`` (pickled objects allowed) plus members given as raw ``.npy`` bytes."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for key, value in arrays.items():
            zf.writestr(f"{key}.npy", npy_bytes(value))
        for key, data in (raw or {}).items():
            zf.writestr(f"{key}.npy", data)


@pytest.fixture(scope="module")
def good_strokes_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("strokes") / "strokes.npz"
    save_strokes(path, make_strokes(h=24, w=32, n=6, k=4))
    return path


@pytest.fixture(scope="module")
def good_particles_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("particles") / "particles.npz"
    save_particles(path, small_sand())
    return path


def strokes_arrays(path) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def nothing_written(folder) -> bool:
    return not folder.exists() or not any(folder.iterdir())


def refused_by_every_reader(tmp_path, capsys, good_file, change, words, commands) -> None:
    """``change`` the arrays of ``good_file`` into ``in/bad.npz``; every command of ``commands(bad, out)``
    exits 1 with an Error line naming ``words`` and writes nothing under ``out``."""
    data = strokes_arrays(good_file)
    change(data)
    bad = tmp_path / "in" / "bad.npz"
    bad.parent.mkdir()
    write_npz(bad, data)
    out = tmp_path / "out"
    for argv in commands(bad, out):
        refused(capsys, argv, words)
        assert nothing_written(out)


# ------------------------------------------------------ security: the token beyond loopback


def test_studio_beyond_loopback_needs_its_token_on_every_request(tmp_path):
    from sandwarp.studio.server import StudioServer, cookie_name
    from sandwarp.studio.session import Session

    with StudioServer("0.0.0.0", 0, session=Session(small_sand(), tmp_path / "studio")) as server:
        token = server.token
        assert token and len(token) >= 32 and f"?token={token}" in server.url
        base = f"http://127.0.0.1:{server.port}"

        async def body():
            async with aiohttp.ClientSession() as http:
                for path in ("/", "/index.html", "/studio.js", "/files/start.npz", "/ws"):
                    assert (await http.get(base + path)).status == 403, path  # no token: refused
                    assert (await http.get(f"{base}{path}?token=wrong")).status == 403, path
                with pytest.raises(aiohttp.WSServerHandshakeError) as no_token:
                    await http.ws_connect(base + "/ws", origin=base)
                assert no_token.value.status == 403
                page = await http.get(f"{base}/?token={token}")
                assert page.status == 200 and f"/studio.js?token={token}" in await page.text()
                assert page.cookies[cookie_name(server.port)].value == token
                assert (await http.get(f"{base}/studio.js?token={token}")).status == 200
                header = {"Authorization": f"token {token}"}
                assert (await http.get(base + "/files/start.npz", headers=header)).status == 200
                async with http.ws_connect(f"{base}/ws?token={token}", origin=base) as ws:
                    assert (await _receive_until(ws, _is("hello")))["image_size"] == [24, 32]

        asyncio.run(body())


def test_studio_on_loopback_needs_no_token(tmp_path):
    from sandwarp.studio.server import StudioServer, is_loopback

    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost") and is_loopback("127.0.0.2")
    assert not is_loopback("0.0.0.0") and not is_loopback("::") and not is_loopback("192.168.1.4")
    with StudioServer("127.0.0.1", 0) as server:
        assert server.token is None and "token" not in server.url

        async def body():
            async with aiohttp.ClientSession() as http:
                assert (await http.get(f"http://127.0.0.1:{server.port}/")).status == 200
                assert (await http.get(f"http://127.0.0.1:{server.port}/?token=anything")).status == 200

        asyncio.run(body())


def test_studio_cli_prints_a_token_url_when_bound_beyond_loopback(tmp_path, good_particles_file):
    import signal
    import urllib.error
    import urllib.request

    proc = start_sandwarp("studio", good_particles_file, "--host", "0.0.0.0", "--port", 0, "--device", "cpu",
                          "--out", tmp_path / "out")
    try:
        url = None
        for line in proc.stdout:
            if "open http" in line:
                url = line.split("open ")[1].split()[0]
                break
        assert url is not None and "?token=" in url
        with urllib.request.urlopen(url, timeout=30) as page:
            assert b"sandwarp studio" in page.read()
        with pytest.raises(urllib.error.HTTPError) as no_token:
            urllib.request.urlopen(url.split("?")[0], timeout=30)
        assert no_token.value.code == 403
        for line in proc.stdout:  # Ctrl-C once the session is up; an interrupt while the sand is
            if "particles ready" in line:  # still being prepared is a separate case (see the issue note)
                break
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
    finally:
        proc.kill()


# --------------------------------------------------------------- data loss: studio --out


def test_studio_refuses_a_folder_with_an_earlier_session_and_deletes_nothing(tmp_path, capsys, good_particles_file):
    from sandwarp.studio.session import Session

    out = tmp_path / "studio"
    out.mkdir()
    (out / "edits.json").write_text('{"recorded": "yesterday"}')
    (out / "session.mp4").write_bytes(b"old video")
    refused(capsys, ["studio", str(good_particles_file), "--device", "cpu", "--out", str(out)], "--overwrite")
    with pytest.raises(SandwarpError, match="earlier studio session"):
        Session(small_sand(), out)
    assert (out / "edits.json").read_text() == '{"recorded": "yesterday"}'
    assert (out / "session.mp4").read_bytes() == b"old video" and not (out / "start.npz").exists()
    session = Session(small_sand(), out, overwrite=True)  # asked for: the old record goes
    assert (out / "start.npz").is_file() and not (out / "edits.json").exists()
    command(session, op="export_edits")
    with pytest.raises(SandwarpError, match="earlier studio session"):  # a second session, same folder
        Session(small_sand(), out)


# ------------------------------------------------------------- one validator per format


@pytest.mark.parametrize("change, words", [
    (lambda d: d.update(height=np.array("abc")), "height"),
    (lambda d: d.update(means=np.float32(3.0)), "means"),
    (lambda d: d.update(scales=np.full_like(d["scales"], 1e30)), "scales"),
    (lambda d: d.update(height=np.int32(100000), width=np.int32(100000)), "8192"),
    (lambda d: d.update(opacity=np.full_like(d["opacity"], -5.0)), "opacity"),
    (lambda d: d.update(opacity=np.full_like(d["opacity"], 1.5)), "opacity"),
    (lambda d: d.update(scales=np.full_like(d["scales"], 1e-30)), "scales"),
    (lambda d: d.update(means=d["means"].astype(np.float64) * 1e300), "means"),
    (lambda d: d.update(offsets=d["offsets"].astype(np.int64) + 2**40), "32 bits"),
    (lambda d: d.update(scales=d["scales"].astype(np.complex64)), "dtype"),
    (lambda d: d.update(scales=np.array([["1", "2"]] * len(d["scales"]))), "dtype"),
    (lambda d: d.update(meta=np.array("[" * 100000 + "]" * 100000)), "meta"),
    (lambda d: d.update(region=np.array([object()] * len(d["region"]), dtype=object)), "region"),
    (lambda d: d.pop("layer"), "layer"),
])
def test_bad_strokes_are_refused_alike_by_every_reader(tmp_path, capsys, good_strokes_file, change, words):
    refused_by_every_reader(tmp_path, capsys, good_strokes_file, change, words, lambda bad, out: (
        ["render-video", str(bad), "-o", str(out / "v.gif"), "--seconds", "0.2", "--device", "cpu"],
        ["lift", str(bad), "-o", str(out / "p.npz")],
        ["studio", str(bad), "--device", "cpu", "--out", str(out / "studio")]))


def test_sizes_are_checked_from_the_headers_before_anything_is_allocated(tmp_path, capsys, good_strokes_file):
    data = strokes_arrays(good_strokes_file)
    n = len(data["scales"])
    cases = {"means": header_only((4 * 10**9, 2)), "offsets": header_only((10**9,), "<i4"),
             "scales": header_only((10**6, 10**6)), "meta": header_only((), "<U1000000000"),
             "angles": b"not an npy array at all"}
    for key, raw in cases.items():
        bad = tmp_path / f"{key}.npz"
        write_npz(bad, {k: v for k, v in data.items() if k != key}, {key: raw})
        t0 = time.perf_counter()
        with pytest.raises(SandwarpError, match=key):
            load_strokes(bad)
        assert time.perf_counter() - t0 < 5, key  # refused from the header, nothing read or allocated
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good_strokes_file.read_bytes()[:-40])
    refused(capsys, ["lift", str(truncated), "-o", str(tmp_path / "p.npz")])
    assert n and not (tmp_path / "p.npz").exists()


@pytest.mark.parametrize("change, words", [
    (lambda d: d.update(velocities=np.full_like(d["velocities"], 1e30)), "velocities"),
    (lambda d: d.update(volumes=np.full_like(d["volumes"], 1e3)), "volume"),
    (lambda d: d.update(color=np.full_like(d["color"], -1.0)), "color"),
    (lambda d: d.update(background=np.array([2.0, 0.5, 0.5], np.float32)), "background"),
    (lambda d: d.update(positions=np.float32(1.0)), "positions"),
    (lambda d: d.update(domain=np.array('{"origin": ' + "[" * 100000 + "]" * 100000 + "}")), "domain"),
    (lambda d: d.update(domain=np.array(str(d["domain"]).replace('"dx": ', '"dx": 1' + "0" * 400 + ", \"x\": "))),
     "domain"),
    (lambda d: d.update(material=np.array('{"density": ' + "9" * 5000 + "}")), "material"),
    (lambda d: d.update(stroke=np.full(len(d["stroke"]), 2**40, np.int64)), "32 bits"),
])
def test_bad_particles_are_refused_by_simulate_and_studio(tmp_path, capsys, good_particles_file, change, words):
    refused_by_every_reader(tmp_path, capsys, good_particles_file, change, words, lambda bad, out: (
        ["simulate", str(bad), "-o", str(out / "sim"), "--seconds", "0.01", "--device", "cpu"],
        ["studio", str(bad), "--device", "cpu", "--out", str(out / "studio")]))


# ------------------------------------------------------------------------- JSON with limits


@pytest.mark.parametrize("text, words", [
    ('{"format": "sandwarp.edits/1", "actions": ' + "[" * 100000 + "]" * 100000 + "}", "nested"),
    ('{"format": "sandwarp.edits/1", "actions": [{"type": "smear", "start": ' + str(10**400) + ', "duration": 1}]}',
     "characters"),
    ('{"format": "sandwarp.edits/1", "actions": [{"type": "smear", "start": ' + "7" * 5000 + ', "duration": 1}]}',
     "characters"),
    ('{"format": "sandwarp.edits/1", "actions": [{"type": "smear", "start": 1e400, "duration": 1}]}', "range"),
    ('{"format": "sandwarp.edits/1", "actions": [{"type": "freeze", "start": NaN, "duration": 1}]}', "finite"),
    ('{"format": ' + str(10**60) + ', "actions": []}', "format"),
])
def test_hostile_edits_json_is_refused_in_one_line(tmp_path, capsys, good_particles_file, text, words):
    edits = tmp_path / "edits.json"
    edits.write_text(text)
    out = tmp_path / "out"
    refused(capsys, ["simulate", str(good_particles_file), "--edits", str(edits), "-o", str(out / "sim"),
                     "--seconds", "0.01", "--device", "cpu"], words)
    assert nothing_written(out)


def test_hostile_plan_json_is_refused_in_one_line(tmp_path, capsys):
    image = tmp_path / "photo.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)).save(image)
    for name, text in (("deep", '{"format": "sandwarp.plan/1", "regions": ' + "[" * 100000 + "]" * 100000 + "}"),
                       ("bigint", '{"format": "sandwarp.plan/1", "width": ' + str(10**400) + "}"),
                       ("digits", '{"format": "sandwarp.plan/1", "width": ' + "1" * 5000 + "}")):
        plan = tmp_path / f"{name}.json"
        plan.write_text(text)
        refused(capsys, ["fit", str(image), "--plan", str(plan), "-o", str(tmp_path / "out"), "--iterations", "1",
                         "--device", "cpu"], "plan")
        assert nothing_written(tmp_path / "out")


def test_hostile_websocket_messages_get_an_error_reply_and_the_connection_stays(tmp_path):
    from sandwarp.studio.protocol import ProtocolError, parse_message
    from sandwarp.studio.session import Session
    from test_studio import LIMITS, _studio_server

    hostile = ["[" * 100000 + "]" * 100000,
               '{"op": "pointer", "phase": "move", "points": [[' + str(10**400) + ", 1]]}",
               '{"op": "pointer", "phase": "move", "points": [[' + "1" * 5000 + ", 1]]}",
               '{"op": "freeze", "on": true, "safe_radius": ' + str(10**300) + ', "speed_threshold": 1}',
               '{"op": "view", "mode": ["top"]}', '{"op": "pointer", "phase": {"a": 1}, "points": []}',
               '{"op": "pointer", "phase": "down", "points": [[1, 1]], "tool": ["smear"], "radius": 1}']
    for text in hostile:
        with pytest.raises(ProtocolError):
            parse_message(text, LIMITS)
    session = Session(small_sand(), tmp_path / "studio")

    async def body(port):
        base = f"http://127.0.0.1:{port}"
        async with aiohttp.ClientSession() as http, http.ws_connect(base + "/ws", origin=base) as ws:
            await _receive_until(ws, _is("hello"))
            for text in hostile[:3]:
                await ws.send_str(text)
                assert (await _receive_until(ws, _is("error")))["message"]
            await ws.send_str('{"op": "pause"}')
            assert (await _receive_until(ws, lambda m: _is("status")(m) and not m["playing"]))["type"] == "status"
            assert not ws.closed

    asyncio.run(_studio_server(session, body))


def test_safe_json_limits():
    from sandwarp.safe_json import JSONLimitError, loads, nesting_depth

    assert nesting_depth('{"a": "[[[[", "b": [[1]]}') == 3
    assert loads('{"a": [1, 2.5, "x"]}') == {"a": [1, 2.5, "x"]}
    assert loads('{"m": NaN}', allow_constants=True)["m"] != 0
    for text in ("[" * 65 + "]" * 65, "1" * 65, "1e999", "-Infinity", "{", b"\xff\xfe"):
        with pytest.raises(JSONLimitError):
            loads(text)
    with pytest.raises(JSONLimitError, match="bytes"):
        loads("[" + "1," * 100 + "1]", max_bytes=100)


# ----------------------------------------------------------------- unbounded resources


def test_pointer_samples_are_bounded_and_the_page_is_told_it_is_busy(tmp_path):
    from sandwarp.studio.session import MAX_PENDING_POINTS, Session

    session = Session(small_sand(), tmp_path / "studio")
    sent = []
    session.listeners.append((lambda f: None, sent.append))
    command(session, op="pointer", phase="down", tool="smear", points=[[4, 4]], radius=3.0)
    row = [[float(x % 32), float(x % 24)] for x in range(512)]
    for _ in range(200):  # 100k samples, far more than the hand can play
        command(session, op="pointer", phase="move", points=row)
        assert session.pending_points() <= MAX_PENDING_POINTS
    assert any(m.get("type") == "notice" and "busy" in m["message"] for m in sent)
    session.run_tick()  # and the session goes on with the thinned path
    assert session.actions


def test_server_answers_busy_when_too_many_commands_wait(tmp_path, monkeypatch):
    from sandwarp.studio import server
    from sandwarp.studio.session import Session

    session = Session(small_sand(), tmp_path / "studio")

    class Client:
        def __init__(self):
            self.messages = []

        def push_message(self, m):
            self.messages.append(m)

    client = Client()
    monkeypatch.setattr(session, "pending_commands", lambda: server.MAX_QUEUED_COMMANDS)
    server._receive(session, client, '{"op": "play"}')
    assert client.messages[-1]["type"] == "error" and "busy" in client.messages[-1]["message"]
    server._receive(session, client, "[" * 30000 + "]" * 30000)
    assert client.messages[-1]["type"] == "error"


def test_save_state_is_rate_limited_and_capped(tmp_path, monkeypatch):
    from sandwarp.studio import session as session_module
    from sandwarp.studio.session import Session

    session = Session(small_sand(), tmp_path / "studio")
    command(session, op="save_state")
    with pytest.raises(SandwarpError, match="at most one every"):
        command(session, op="save_state")
    monkeypatch.setattr(session_module, "SAVE_INTERVAL", 0.0)
    monkeypatch.setattr(session_module, "MAX_SAVED_STATES", 3)
    command(session, op="save_state")
    command(session, op="save_state")
    with pytest.raises(SandwarpError, match="saved 3 states"):
        command(session, op="save_state")
    assert len(list((tmp_path / "studio").glob("state_*.npz"))) == 3
    # the page gets the reason; the session goes on
    sent = []
    session.listeners.append((lambda f: None, sent.append))
    session._safely(session.apply, session_module.Simple("save_state"))
    assert sent[-1]["type"] == "error"


def test_simulate_estimates_memory_from_the_header_before_loading(tmp_path, capsys, monkeypatch,
                                                                    good_particles_file):
    from sandwarp import resources

    data = strokes_arrays(good_particles_file)
    m = 10_000_000  # declared, not stored: the file is a few kB
    raw = {"positions": header_only((m, 3)), "velocities": header_only((m, 3)), "volumes": header_only((m,)),
           "stroke": header_only((m,), "<i4"), "gaussian": header_only((m,), "<i4"), "color": header_only((m, 3))}
    big = tmp_path / "big.npz"
    write_npz(big, {k: v for k, v in data.items() if k not in raw}, raw)
    assert big.stat().st_size < 100_000
    monkeypatch.setattr(resources, "available_memory", lambda: 2**30)
    refused(capsys, ["simulate", str(big), "-o", str(tmp_path / "sim"), "--device", "cpu"], "--budget", "10,000,000")
    assert nothing_written(tmp_path / "sim")


def test_lift_budget_is_checked_against_memory(tmp_path, capsys, monkeypatch, good_strokes_file):
    from sandwarp import resources

    monkeypatch.setattr(resources, "available_memory", lambda: 2**30)
    refused(capsys, ["lift", str(good_strokes_file), "-o", str(tmp_path / "p.npz"), "--budget", "200000000"],
            "--budget")
    assert not (tmp_path / "p.npz").exists()


def test_a_long_smear_is_clipped_to_the_simulated_time(good_particles_file, tmp_path, capsys):
    from sandwarp.physics.edits import Pour, Smear
    from sandwarp.physics.simulate import EditSchedule, unit_volume

    p = load_particles(good_particles_file)
    long_smear = Smear(0.0, 1e5, np.array([[2.0, 2.0], [30.0, 20.0]]), 3.0, 2.0, 1.0)
    long_pour = Pour(0.0, 1e5, np.array([[2.0, 2.0], [30.0, 20.0]]), 50.0, 2.0, 2.0)
    schedule = EditSchedule([long_smear, long_pour], p, unit_volume(p))
    stops = list(schedule.stops((k / 30 for k in range(3)), 0.05))
    assert 10 <= len(stops) <= 30  # every 5 ms of 0.05 s, not of 1e5 s
    assert schedule.pour_particles(0.05) < 10_000 < schedule.pour_particles()
    edits = tmp_path / "edits.json"
    edits.write_text(json.dumps({"format": "sandwarp.edits/1", "actions": [
        {"type": "smear", "start": 0, "duration": 1e5, "path": [[2, 2], [30, 20]], "radius": 3, "depth": 2,
         "strength": 1}]}))
    t0 = time.perf_counter()
    code, _, err = run_cli(["simulate", str(good_particles_file), "--edits", str(edits), "-o", str(tmp_path / "sim"),
                            "--seconds", "0.05", "--device", "cpu"], capsys)
    assert code == 0 and (tmp_path / "sim" / "final.npz").is_file() and time.perf_counter() - t0 < 120, err


def test_many_short_smears_are_checked_in_n_log_n_and_the_count_is_capped(good_particles_file, tmp_path, capsys):
    from sandwarp.physics.edits import MAX_ACTIONS, Smear
    from sandwarp.physics.simulate import EditSchedule, unit_volume
    from sandwarp.physics.solver import MAX_CONTACTS

    p = load_particles(good_particles_file)
    path = np.array([[2.0, 2.0], [5.0, 4.0]])
    smears = [Smear(i * 0.01, 0.01, path, 3.0, 2.0, 0.5) for i in range(79_000)]
    schedule = EditSchedule(smears, p, unit_volume(p))
    t0 = time.perf_counter()
    schedule.check_overlaps(MAX_CONTACTS)
    assert [i for i, _ in schedule.active(0.015)] == [1]
    assert [i for i, _ in schedule.active(789.995)] == [78_999]
    assert time.perf_counter() - t0 < 5  # was quadratic: minutes
    over = [Smear(0.0, 1.0, path, 3.0, 2.0, 0.5)] * (MAX_CONTACTS + 1)
    with pytest.raises(SandwarpError, match="at the same time"):
        EditSchedule(over, p, unit_volume(p)).check_overlaps(MAX_CONTACTS)
    edits = tmp_path / "edits.json"
    action = {"type": "freeze", "start": 0, "duration": 1, "safe_radius": 1, "speed_threshold": 1}
    edits.write_text(json.dumps({"format": "sandwarp.edits/1", "actions": [action] * (MAX_ACTIONS + 1)}))
    refused(capsys, ["simulate", str(good_particles_file), "--edits", str(edits), "-o", str(tmp_path / "sim"),
                     "--device", "cpu"], "at most 100,000")
    edits.write_text(json.dumps({"format": "sandwarp.edits/1", "actions": [action] * 100}))
    refused(capsys, ["simulate", str(good_particles_file), "--edits", str(edits), "-o", str(tmp_path / "sim"),
                     "--device", "cpu"], "freezes act")


def test_simulate_refuses_more_frames_than_it_may_write(good_particles_file, tmp_path, capsys):
    refused(capsys, ["simulate", str(good_particles_file), "-o", str(tmp_path / "sim"), "--seconds", "100000",
                     "--fps", "1000", "--device", "cpu"], "frames", "--seconds")
    assert nothing_written(tmp_path / "sim")


# ------------------------------------------------------------ tracebacks become Error lines


def test_an_image_too_thin_at_the_fit_size_is_refused_before_any_work(tmp_path, capsys):
    thin = tmp_path / "thin.png"
    Image.fromarray(np.zeros((16, 2000, 3), np.uint8)).save(thin)
    out = tmp_path / "out"
    refused(capsys, ["fit", str(thin), "-o", str(out), "--size", "64", "--iterations", "2", "--device", "cpu"],
            "--size")
    assert nothing_written(out)  # no checkpoint.pt either
    refused(capsys, ["plan", str(thin), "-o", str(out), "--size", "64"], "--size")
    refused(capsys, ["studio", str(thin), "--size", "64", "--device", "cpu", "--out", str(out / "studio")], "--size")
    assert nothing_written(out)


def test_ctrl_c_while_the_commands_are_imported_is_interrupted_not_a_traceback(monkeypatch, capsys):
    from sandwarp.cli import main as main_module

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(main_module, "_register", interrupted)
    code, _out, err = run_cli(["--help"], capsys)
    assert code == 130 and err.strip() == "Interrupted."


def test_click_path_checks_are_one_error_line_and_exit_1(tmp_path, capsys, good_strokes_file, good_particles_file):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    cases = [["fit", str(tmp_path), "-o", str(tmp_path / "o")],
             ["simulate", str(good_particles_file), "-o", str(a_file)],
             ["lift", str(good_strokes_file), "-o", str(tmp_path)],
             ["evaluate", str(tmp_path), "--target", str(a_file), "--json", str(tmp_path)],
             ["studio", "--out", str(a_file)],
             ["plan", str(tmp_path), "-o", str(tmp_path / "o")]]
    for argv in cases:
        refused(capsys, argv)
    assert not (tmp_path / "o").exists()


def test_a_slow_cpu_fit_is_announced_with_an_estimate_before_it_starts(tmp_path, capsys, monkeypatch):
    from sandwarp.cli import fit as fit_module

    big = tmp_path / "big.png"
    png_header_only(big, 4096, 4096)

    def not_here(*args, **kwargs):
        raise SandwarpError("stopped before fitting")

    monkeypatch.setattr(fit_module, "fit_image", not_here)
    code, _out, err = run_cli(["fit", str(big), "-o", str(tmp_path / "o"), "--size", "4096", "--device", "cpu",
                               "--no-plan"], capsys)
    assert code == 1 and "stopped before fitting" in err
    warning = next(line for line in err.splitlines() if line.startswith("warning:"))
    assert "4096x4096" in warning and " h " in warning and "--size" in warning
    code, _out, err = run_cli(["fit", str(big), "-o", str(tmp_path / "o"), "--size", "128", "--device", "cpu",
                               "--no-plan"], capsys)
    assert "warning:" not in err  # a quick fit says nothing


def test_an_absurd_grain_or_friction_rise_is_refused(tmp_path, capsys, good_strokes_file, good_particles_file):
    """The μ(I) material options are bounded like the others: one Error line, nothing written."""
    refused(capsys, ["lift", str(good_strokes_file), "-o", str(tmp_path / "p.npz"), "--grain-diameter", "2"],
            "grain_diameter")
    assert not (tmp_path / "p.npz").exists()
    refused(capsys, ["simulate", str(good_particles_file), "-o", str(tmp_path / "sim"), "--device", "cpu",
                     "--friction-rise", "nan"], "friction_rise")
    assert nothing_written(tmp_path / "sim")
