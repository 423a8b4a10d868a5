"""``annotate review --serve`` without a browser: the decision log, the server's security
checks through a real HTTP client, the gestures' meaning, and the command's bad input."""

from __future__ import annotations

import http.client
import json
import urllib.parse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from annotate import review  # noqa: E402
from annotate.cli import cli  # noqa: E402
from annotate.review_decisions import Decision, DecisionAction, read_decisions  # noqa: E402
from annotate.review_frames import FrameStore  # noqa: E402
from annotate.review_scan import scan_video  # noqa: E402
from annotate.review_server import ReviewServer, ServeOptions, allowed_hosts  # noqa: E402
from annotate.review_session import BrowserReview  # noqa: E402
from annotate.review_state import ReviewLog, log_path  # noqa: E402
from hitme.camerafile import load_camera  # noqa: E402
from hitme.cli import run  # noqa: E402
from hitme.gridfile import load_grid  # noqa: E402
from hitme.schemas import BOUNCES_COLUMNS  # noqa: E402
from hitme.video import read_frame_times  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"
needs_sample = pytest.mark.skipif(not (SAMPLE / "overhead.mp4").exists(), reason="no data/sample")


def sample_table() -> pd.DataFrame:
    """The sample's true bounces as a bounces.csv with error bars; one of them doubtful."""
    t = pd.read_csv(SAMPLE / "truth_bounces.csv")[list(BOUNCES_COLUMNS)].copy()
    t = t.astype({c: float for c in ("sigma_t_s", "sigma_x_m", "sigma_y_m", "confidence")})
    t[["sigma_t_s", "sigma_x_m", "sigma_y_m"]] = [0.002, 0.003, 0.003]
    t.loc[4, "confidence"] = 0.5
    return t


# --- the decision log -----------------------------------------------------------------------

def test_log_writes_every_change_undoes_and_resumes(tmp_path):
    path = tmp_path / "r.decisions.csv"
    log = ReviewLog(path)
    assert not log.resumed and not path.exists()
    log.set("t1b2", Decision(1, 2, "reject"))
    assert read_decisions(path) == [Decision(1, 2, "reject")]
    log.set("t1b2", Decision(1, 2, "move", x_m=1.0, y_m=2.0))
    key = log.add(Decision(2, None, "add", t_s=3.0, x_m=0.5, y_m=0.6))
    assert key == "a1" and len(read_decisions(path)) == 2
    assert log.undo() and log.undo()  # multi-level
    assert read_decisions(path) == [Decision(1, 2, "reject")]
    assert log.redo()
    assert read_decisions(path)[0].action is DecisionAction.MOVE
    assert log.counts() == (2, 1)
    log.set("t3b1", Decision(3, 1, "keep"))  # a new change drops what could be redone
    assert log.counts() == (3, 0) and not log.redo()
    # A restarted server resumes from the file: same decisions, added bounces renumbered.
    again = ReviewLog(path)
    assert again.resumed and again.decisions() == log.decisions()
    assert again.add(Decision(2, None, "add", t_s=4.0, x_m=0.5, y_m=0.6)) == "a1"
    assert log_path(tmp_path / "r.csv") == path


def test_log_refuses_an_unreadable_file(tmp_path):
    from annotate.errors import AnnotateError

    path = tmp_path / "r.decisions.csv"
    path.write_text("throw,bounce,action,t_s,x_m,y_m\n1,1,teleport,,,\n")
    with pytest.raises(AnnotateError, match="unknown action"):
        ReviewLog(path)


def test_allowed_hosts_and_bind_address():
    assert "localhost:9" in allowed_hosts("127.0.0.1", 9)
    assert allowed_hosts("::1", 9) >= {"[::1]:9", "127.0.0.1:9"}
    with pytest.raises(ValueError, match="not a loopback address"):
        ServeOptions("0.0.0.0")
    assert ServeOptions("0.0.0.0", allow_remote=True).host == "0.0.0.0"
    assert ServeOptions().token != ServeOptions().token  # a fresh secret each time


# --- a live server on the sample ------------------------------------------------------------

@pytest.fixture(scope="module")
def served(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("serve")
    table = sample_table()
    order = review.review_order(table)
    spec = load_grid(SAMPLE / "grid.json")
    log = ReviewLog(tmp / "out.decisions.csv")
    # A small store: the frame cache spills to its folder, which stopping removes.
    store = FrameStore(memory_bytes=1 << 20, folder=tmp)
    scan = scan_video(SAMPLE / "overhead.mp4", table, order, spec,
                      load_camera(SAMPLE / "overhead_camera.yaml"), store=store)
    br = BrowserReview(scan, table, spec, SAMPLE / "overhead.mp4", log, 0.085, 0.005)
    server = ReviewServer(br, ServeOptions(port=0))
    server.start()
    yield server
    server.stop()
    assert not list(tmp.glob("hitme-review-frames-*"))


def _request(server, method, path, headers=None, body=None, host=None):
    """A raw request (http.client sends the path as given: no normalising of ``..``)."""
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    h = {"Host": host or f"127.0.0.1:{server.port}", **(headers or {})}
    data = None if body is None else json.dumps(body).encode()
    if data is not None:
        h["Content-Type"] = "application/json"
    conn.request(method, path, body=data, headers=h)
    r = conn.getresponse()
    out = (r.status, dict(r.getheaders()), r.read())
    conn.close()
    return out


def _auth(server):
    return {"X-Review-Token": server.options.token}


@needs_sample
def test_no_token_or_a_wrong_one_is_403(served):
    for path in ("/", "/api/session", "/static/review.js", "/api/view/t1b1/0"):
        assert _request(served, "GET", path)[0] == 403
    assert _request(served, "GET", "/api/session", {"X-Review-Token": "guess"})[0] == 403
    assert _request(served, "GET", "/api/session?token=guess")[0] == 403
    assert _request(served, "POST", "/api/undo", body={})[0] == 403
    assert _request(served, "GET", "/api/session", _auth(served))[0] == 200


@needs_sample
def test_the_token_in_the_url_becomes_a_cookie(served):
    token = urllib.parse.quote(served.options.token)
    status, headers, _ = _request(served, "GET", f"/?token={token}")
    assert status == 303 and headers["location"] == "/"
    cookie = headers["set-cookie"]
    assert "HttpOnly" in cookie and "samesite=strict" in cookie.lower()
    jar = {"Cookie": cookie.split(";")[0]}
    status, headers, body = _request(served, "GET", "/", jar)
    assert status == 200 and b"review.js" in body
    assert _request(served, "GET", "/api/state", jar)[0] == 200


@needs_sample
def test_wrong_origin_or_host_is_403(served):
    auth = _auth(served)
    assert _request(served, "GET", "/api/state", {**auth, "Origin": "http://evil.example"})[0] == 403
    assert _request(served, "POST", "/api/undo", {**auth, "Origin": "http://evil.example"},
                    body={})[0] == 403
    # DNS rebinding: a page of evil.example whose name now resolves to 127.0.0.1.
    assert _request(served, "GET", "/api/state", auth, host=f"evil.example:{served.port}")[0] == 403
    assert _request(served, "GET", "/api/state", auth, host="127.0.0.1:1")[0] == 403
    ok = {**auth, "Origin": f"http://localhost:{served.port}"}
    assert _request(served, "GET", "/api/state", ok, host=f"localhost:{served.port}")[0] == 200


@needs_sample
def test_path_traversal_and_unknown_paths_are_404(served):
    auth = _auth(served)
    for path in ("/static/../review_server.py", "/static/..%2freview_server.py",
                 "/static/%2e%2e/%2e%2e/pyproject.toml", "/static/../../pyproject.toml",
                 "/static/index.html/../../cli.py", "/static/review.py", "/../../etc/passwd",
                 "/api/view/t1b1/99999", "/api/view/..%2f..%2fetc/0", "/api/overlay/nope/0",
                 "/data/sample/overhead.mp4"):
        status, _, body = _request(served, "GET", path, auth)
        assert status == 404, (path, status)
        assert b"def " not in body and b"[project]" not in body


@needs_sample
def test_gestures_mean_what_they_mean_in_the_window(served):
    auth = _auth(served)
    br = served.review
    p = br.data.panels[0]
    key = f"t{p.throw}b{p.bounce}"
    k = br.nearest_index(p.t_s)
    # A click 10 mm east of where the automatic bounce puts the ball at that frame's time
    # moves the floor point 10 mm east (any frame, not only the nearest).
    ov = json.loads(_request(served, "GET", f"/api/overlay/{key}/{k + 1}", auth)[2])
    ex, ey = ov["expected_xy"]
    status, _, body = _request(served, "POST", "/api/decide", auth, body={
        "key": key, "op": "point", "frame": k + 1, "x_m": ex + 0.01, "y_m": ey})
    assert status == 200, body
    d = read_decisions(br.log.path)[-1]
    assert d.action is DecisionAction.MOVE and d.t_s is None
    assert d.x_m == pytest.approx(p.x_m + 0.01, abs=2e-6)  # the overlay is sent to 1 µm
    assert d.y_m == pytest.approx(p.y_m, abs=2e-6)
    # The frame nearest the automatic time means "keep the time"; another frame re-times.
    _request(served, "POST", "/api/decide", auth, body={"key": key, "op": "time", "frame": k + 3})
    assert read_decisions(br.log.path)[-1].t_s == pytest.approx(br.times[k + 3])
    _request(served, "POST", "/api/decide", auth, body={"key": key, "op": "time", "frame": k})
    assert read_decisions(br.log.path)[-1].t_s is None
    # Bad gestures are 400/404 with a message, and change nothing.
    before = br.log.path.read_text()
    for body, code in [({"key": "t1b1", "op": "teleport"}, 400), ({"key": "t9b9", "op": "reject"}, 404),
                       ({"key": "t1b1", "op": "time", "frame": 10 ** 6}, 404),
                       ({"key": "t1b1", "op": "point", "frame": 3}, 400)]:
        status, _, out = _request(served, "POST", "/api/decide", auth, body=body)
        assert status == code and "error" in json.loads(out), body
    assert _request(served, "POST", "/api/decide", auth | {"Content-Type": "text/plain"})[0] == 400
    assert br.log.path.read_text() == before
    # Views: any frame, a JPEG of the view's size.
    import cv2

    status, headers, jpg = _request(served, "GET", f"/api/view/t1b1/{len(br.times) - 1}", auth)
    img = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_COLOR)
    assert status == 200 and headers["content-type"] == "image/jpeg"
    assert img.shape[:2] == (p.view.size_px, p.view.size_px)


@needs_sample
def test_views_from_the_store_are_those_of_a_direct_decode(served):
    """Any item's view of any frame, made from the frames the one decode stored (key and
    delta blobs, some spilled to disk), has the bytes of the view made from a direct decode;
    the track and every frame were there before the server started."""
    from annotate.review_views import render_view
    from hitme.video import PixelFormat, read_frames

    br = served.review
    n = len(br.times)
    assert br.frames.stored == n and br.track is not None and len(br.track.t_s) > n // 3
    frames = [0, 1, n // 3, n // 2, n - 2, n - 1]
    direct = {f.index: f for f in read_frames(SAMPLE / "overhead.mp4", PixelFormat.YUV420P)
              if f.index in frames}
    keys = list(br.panels)[:3]
    for key in keys:  # the crop the store keeps holds every bounce's view
        assert br.frames.crop.covers(br.maps.of(key, br.panels[key].view))
    for key in keys:
        for k in frames:
            br.views._views.pop((key, k), None)
            assert br.view(key, k) == render_view(direct[k],
                                                  br.maps.of(key, br.panels[key].view))
    blobs = [br.frames.store.get(k)[:1] for k in range(n)]
    assert blobs.count(b"K") < n // 4 and blobs.count(b"D") > n // 2  # mostly differences
    # The fixture's store is small: the decode spilled to disk (removed when it stops).
    assert br.frames.store.on_disk > 0 and br.frames.store.folder.exists()
    assert br.frames._decoder is None  # nothing was decoded again


class _CountingContainer:
    """A PyAV container that counts the decodes started on it and the frames they gave."""

    def __init__(self, container, counts: dict) -> None:
        self._c = container
        self._counts = counts

    def decode(self, *args, **kwargs):
        self._counts["decodes"] += 1
        for frame in self._c.decode(*args, **kwargs):
            self._counts["frames"] += 1
            yield frame

    def __getattr__(self, name):
        return getattr(self._c, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return self._c.__exit__(*exc)


def _counting_decodes(av, monkeypatch, tmp_path):
    """Count every decode (``av.open``) and frame from now on; the sample's table and its
    bounces.csv in ``tmp_path``. Returns (counts, table, bounces path)."""
    counts = {"decodes": 0, "frames": 0}
    real_open = av.open
    monkeypatch.setattr(av, "open", lambda *a, **k: _CountingContainer(real_open(*a, **k),
                                                                      counts))
    table = sample_table()
    bounces = tmp_path / "bounces.csv"
    table.to_csv(bounces, index=False)
    return counts, table, bounces


@needs_sample
def test_one_review_session_decodes_the_video_once(tmp_path, monkeypatch):
    """A whole served review (start-up, the page's session and track, every frame's view of
    a bounce, an overlay, finish) decodes the video exactly once, in order: no second decode
    for the frame clock, none for the frame cache, no seek."""
    import threading

    import av

    counts, table, bounces = _counting_decodes(av, monkeypatch, tmp_path)
    log = log_path(tmp_path / "reviewed.csv")
    config = review.ReviewConfig(bounces, review.ReviewMode.SERVE, SAMPLE / "overhead.mp4",
                                 SAMPLE / "grid.json", SAMPLE / "overhead_camera.yaml",
                                 serve=ServeOptions(port=0), log=log)
    served: dict = {}

    def person(url: str) -> None:
        port, token = int(url.split(":")[2].split("/")[0]), url.split("token=")[1]
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)

        def ask(method, path, body=None):
            for _ in range(200):  # until the server listens
                try:
                    conn.request(method, path, body=body, headers={
                        "Host": f"127.0.0.1:{port}", "X-Review-Token": token,
                        "Content-Type": "application/json"})
                    break
                except ConnectionRefusedError:
                    threading.Event().wait(0.05)
            r = conn.getresponse()
            return r.status, r.read()

        session = json.loads(ask("GET", "/api/session")[1])
        key = session["items"][0]["key"]
        served["views"] = [ask("GET", f"/api/view/{key}/{k}")[0]
                           for k in range(len(session["frame_times_s"]))]
        served["track"] = json.loads(ask("GET", "/api/track")[1])["ready"]
        served["overlay"] = ask("GET", f"/api/overlay/{key}/3")[0]
        served["finish"] = ask("POST", "/api/finish", b"{}")[0]
        conn.close()

    def on_ready(url: str, resumed: int) -> None:
        threading.Thread(target=person, args=(url,), daemon=True).start()

    result = review.run_review(config, on_ready=on_ready)
    decoded = dict(counts)
    n = len(read_frame_times(SAMPLE / "overhead.mp4"))
    assert served["views"] == [200] * n and served["track"] is True
    assert served["overlay"] == 200 and served["finish"] == 200
    assert result.reviewed is not None and len(result.reviewed) == len(table)
    assert decoded == {"decodes": 1, "frames": n}


@needs_sample
def test_the_sheet_decodes_the_video_once_up_to_the_last_bounce(tmp_path, monkeypatch):
    """The other reviews built on collect_panels (the sheet; the window shares the path)
    decode once too, and no further than the last bounce's frames."""
    import av

    counts, table, bounces = _counting_decodes(av, monkeypatch, tmp_path)
    result = review.run_review(review.ReviewConfig(
        bounces, review.ReviewMode.SHEET, SAMPLE / "overhead.mp4", SAMPLE / "grid.json",
        SAMPLE / "overhead_camera.yaml"))
    decoded = dict(counts)
    times = read_frame_times(SAMPLE / "overhead.mp4")
    last = int(np.searchsorted(times, table["t_s"].max()))
    assert len(result.data.panels) == len(table)
    assert all(len(p.images) == 5 for p in result.data.panels)
    assert decoded["decodes"] == 1 and last + 3 <= decoded["frames"] <= last + 6


# --- the command ----------------------------------------------------------------------------

def _fails(capsys, *args, match):
    code = run(cli, "annotate", ["review", *map(str, args)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and match in err, err
    assert "Traceback" not in err


@needs_sample
def test_cli_serve_bad_input_is_one_line_before_any_server(tmp_path, capsys):
    b = tmp_path / "b.csv"
    sample_table().to_csv(b, index=False)
    v, g = SAMPLE / "overhead.mp4", SAMPLE / "grid.json"
    out = tmp_path / "out.csv"
    _fails(capsys, b, "--video", v, "--grid", g, "--serve", match="missing -o")
    _fails(capsys, b, "--grid", g, "-o", out, "--serve", match="need --video and --grid")
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, "--serve", "--sheet",
           tmp_path / "s.pdf", match="--sheet does not apply with --serve")
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, "--serve", "--save-decisions",
           tmp_path / "s.csv", match="--save-decisions does not apply with --serve")
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, "--port", "9000",
           match="apply only with --serve")
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, "--ball-colour", "#e05020",
           match="--ball-colour applies only with --serve")
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, "--chroma-siting", "center",
           match="--chroma-siting applies only with --serve")  # given, though the default
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, "--serve", "--ball-colour",
           "#808080", match="--ball-colour")
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, "--serve", "--chroma-siting",
           "topleft", match="--chroma-siting")
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, "--serve", "--host", "0.0.0.0",
           match="is not a loopback address")
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, "--serve", "--port", "70000",
           match="70000")
    _fails(capsys, tmp_path / "none.csv", "--video", v, "--grid", g, "-o", out, "--serve",
           match="no such file")
    bad = tmp_path / "bad.csv"
    bad.write_text(b.read_text().replace(",auto", ",robot", 1))
    _fails(capsys, bad, "--video", v, "--grid", g, "-o", out, "--serve",
           match="column source must be one of auto, manual")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video")
    _fails(capsys, b, "--video", junk, "--grid", g, "-o", out, "--serve",
           match="junk.mp4: cannot open as a video")
    log_path(out).write_text("throw,bounce,action,t_s,x_m,y_m\n1,1,smudge,,,\n")
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, "--serve",
           match="out.decisions.csv: data row 1: unknown action")
    out.write_text("keep me")
    _fails(capsys, b, "--video", v, "--grid", g, "-o", out, "--serve", match="exists")
    assert out.read_text() == "keep me"


def test_cli_allow_remote_warns(tmp_path, capsys):
    # The warning comes before any work (here the missing table then stops the command).
    code = run(cli, "annotate", ["review", str(tmp_path / "none.csv"), "--video", str(tmp_path / "v.mp4"),
                     "--grid", str(tmp_path / "g.json"), "-o", str(tmp_path / "o.csv"),
                     "--serve", "--host", "0.0.0.0", "--allow-remote"])
    err = capsys.readouterr().err
    assert code == 2 and "other machines can reach the review page" in err


@needs_sample
def test_responses_do_not_wait_for_the_clients_delayed_ack(served):
    # Regression: a listening socket made without IPPROTO_TCP made asyncio skip TCP_NODELAY
    # on its connections, and every response took 40-50 ms (the client's delayed ACK).
    import socket
    import time

    assert served.sock.proto == socket.IPPROTO_TCP
    conn = http.client.HTTPConnection("127.0.0.1", served.port, timeout=10)
    spans = []
    for _ in range(6):
        t0 = time.perf_counter()
        conn.request("GET", "/api/state", headers=_auth(served))
        conn.getresponse().read()
        spans.append(time.perf_counter() - t0)
    conn.close()
    # Not a speed target (machines are noisy): the 40 ms stall is what must not be there.
    assert min(spans) < 0.03


def test_review_config_serve_needs_its_options(tmp_path):
    b = tmp_path / "b.csv"
    with pytest.raises(ValueError, match="serve mode needs the serve options"):
        review.ReviewConfig(b, review.ReviewMode.SERVE, video=b, grid=b)
    cfg = review.ReviewConfig(b, "serve", video=b, grid=b, serve=ServeOptions(port=0),
                              log=tmp_path / "b.decisions.csv")
    assert cfg.mode is review.ReviewMode.SERVE


def test_the_served_track_uses_the_ball_colour_and_chroma_siting_it_is_given(monkeypatch,
                                                                           tmp_path):
    """``annotate review --serve --ball-colour --chroma-siting`` reach the detector of the
    ball's track (where a bounce a person adds lies); the track of a blue ball is found with
    its colour and not with the default yellow."""
    from annotate.ball import BallConfig
    from annotate.colour import cbcr_from_rgb
    from annotate.review_views import TrackBuilder
    from hitme.camera import CameraModel
    from hitme.video import Frame

    seen = {}

    def fake(outputs, config, *args):
        seen["config"] = config

    import annotate.cli as annotate_cli

    monkeypatch.setattr(annotate_cli, "_review", fake)
    b = tmp_path / "b.csv"
    b.write_text("throw,bounce,t_s\n")
    (tmp_path / "v.mp4").write_bytes(b"")  # never opened: the review itself is replaced
    (tmp_path / "g.json").write_text("{}")
    code = run(cli, "annotate", ["review", str(b), "--video", str(tmp_path / "v.mp4"), "--grid",
                                 str(tmp_path / "g.json"), "-o", str(tmp_path / "o.csv"),
                                 "--serve", "--ball-colour", "#e05020", "--chroma-siting", "left"])
    assert code == 0
    assert seen["config"].ball == BallConfig(ball_cbcr=cbcr_from_rgb(0xE0, 0x50, 0x20),
                                             chroma_siting="left")

    blue = cbcr_from_rgb(0x20, 0x50, 0xE0)
    h, w = 120, 160
    jj, ii = np.mgrid[0:h // 2, 0:w // 2]
    disc = (ii - 40.0) ** 2 + (jj - 30.0) ** 2 < 8.0 ** 2
    y = np.full((h, w), 120, np.uint8)
    grey = np.full((h // 2, w // 2), 128, np.uint8)
    cb, cr = grey.copy(), grey.copy()
    cb[disc], cr[disc] = round(blue[0]), round(blue[1])
    frames = [Frame.from_planes(0, 0.0, y, grey, grey), Frame.from_planes(1, 0.033, y, cb, cr)]
    camera = CameraModel(np.array([[100.0, 0, 80], [0, 100.0, 60], [0, 0, 1]]), np.zeros(5),
                         w, h, rvec=np.array([np.pi, 0.0, 0.0]), tvec=np.array([0.0, 0.0, 3.0]))
    found = {}
    for name, ball in (("yellow", None), ("blue", BallConfig(ball_cbcr=blue))):
        builder = TrackBuilder(camera, 0.085, ball)
        for f in frames:
            builder.see(f)
        found[name] = len(builder.track().t_s)
    assert found == {"yellow": 0, "blue": 1}


@needs_sample
def test_the_review_config_s_ball_reaches_the_track_builder(monkeypatch, tmp_path):
    """``ReviewConfig.ball`` goes through ``_served`` to ``scan_video`` and from there to the
    ``TrackBuilder`` that detects the ball in every frame (each link stubbed where it is
    called: dropping ``ball=`` at either one fails here)."""
    import annotate.review_scan as review_scan
    from annotate.ball import BallConfig

    class ReachedError(Exception):
        pass

    ball = BallConfig(ball_cbcr=(160.0, 100.0), chroma_siting="left")
    got = {}

    def builder(camera, radius_m, ball_config=None):
        got["builder"] = ball_config
        raise ReachedError

    monkeypatch.setattr(review_scan, "TrackBuilder", builder)
    table = sample_table()
    with pytest.raises(ReachedError):
        review_scan.scan_video(SAMPLE / "overhead.mp4", table, review.review_order(table),
                               load_grid(SAMPLE / "grid.json"),
                               load_camera(SAMPLE / "overhead_camera.yaml"), ball=ball)
    assert got["builder"] is ball

    def scan(*args, **kwargs):
        got["scan"] = kwargs.get("ball")
        raise ReachedError

    monkeypatch.setattr(review_scan, "scan_video", scan)
    config = review.ReviewConfig(tmp_path / "b.csv", review.ReviewMode.SERVE,
                                 video=SAMPLE / "overhead.mp4", grid=SAMPLE / "grid.json",
                                 serve=ServeOptions(port=0), log=tmp_path / "d.csv", ball=ball)
    with pytest.raises(ReachedError):
        review._served(config, table, load_grid(SAMPLE / "grid.json"), None, [], None,
                       ReviewLog(tmp_path / "d.csv"), None, None)
    assert got["scan"] is ball
