"""The annotator's web server alone (no bus, no browser): TLS, the token, the viewer's latest-only
frames, answers handed to the module's handler and its status passed back."""
from __future__ import annotations

import asyncio
import json
import shutil
import ssl
import subprocess

import aiohttp
import numpy as np
import pytest

from r1det.bus import AnnotationRequest, Detections, Image
from r1det.web.server import AnnotatorServer, ServerConfig

W, H = 32, 24


@pytest.fixture
def answers():
    return []


@pytest.fixture
def server(answers):
    def on_answer(body):
        answers.append(body)
        return (200, {"ok": True}) if body.get("request_id") == "r-1" else (404, {"error": "no request"})

    s = AnnotatorServer(ServerConfig(frame_wait=0.3), on_answer, token="secret")
    s.start()
    yield s
    s.stop()


def fetch(coro_fn):
    async def run():
        async with aiohttp.ClientSession() as http:
            return await coro_fn(http)
    return asyncio.run(run())


def test_the_url_carries_the_token_and_a_free_port(server):
    assert server.url == f"http://127.0.0.1:{server.port}/?token=secret" and server.port > 0


def test_answers_go_to_the_handler_and_its_status_comes_back(server, answers):
    base = server.url.split("?")[0]

    async def go(http):
        h = {"X-Token": "secret"}
        ok = await http.post(base + "api/answer", json={"request_id": "r-1"}, headers=h)
        unknown = await http.post(base + "api/answer", json={"request_id": "x"}, headers=h)
        huge = await http.post(base + "api/answer", data=b"[" + b"1," * 40_000 + b"1]", headers=h)
        return ok.status, await ok.json(), unknown.status, await unknown.json(), huge.status

    assert fetch(go) == (200, {"ok": True}, 404, {"error": "no request"}, 413)
    assert answers == [{"request_id": "r-1"}, {"request_id": "x"}]      # the huge one never reached it
    assert server.stats()["refused"] == {"body_too_large": 1}


def test_a_request_from_another_origin_is_refused(server, answers):
    base = server.url.split("?")[0]

    async def go(http):
        h = {"X-Token": "secret"}
        evil = await http.post(base + "api/answer", json={"request_id": "r-1"},
                               headers={**h, "Origin": "http://evil.example"})
        same = await http.post(base + "api/answer", json={"request_id": "r-1"},
                               headers={**h, "Origin": base.rstrip("/")})
        return evil.status, await evil.text(), same.status

    assert fetch(go) == (403, "403: another origin\n", 200)
    assert answers == [{"request_id": "r-1"}] and server.stats()["refused"] == {"other_origin": 1}


def test_the_viewer_gets_the_newest_frame_only_and_204_when_none_is_new(server):
    base = server.url.split("?")[0]
    for seq in range(5):                                               # five frames before the page asks
        server.set_frame(Image.rgb(np.full((H, W, 3), 10 * seq, np.uint8), seq=seq))
    server.set_detections(Detections(image_seq=4, boxes=[[1, 2, 10, 12]], scores=[0.5], labels=["mug"],
                                     classes=["mug", "cup"], width=W, height=H))

    async def go(http):
        h = {"X-Token": "secret"}
        first = await http.get(base + "api/frame?after=-1", headers=h)
        body = await first.read()
        again = await http.get(base + f"api/frame?after={first.headers['X-Frame']}", headers=h)
        return first.status, first.headers, body, again.status

    status, headers, body, again = fetch(go)
    assert status == 200 and headers["Content-Type"] == "image/jpeg" and body[:2] == b"\xff\xd8"
    assert (headers["X-Frame"], headers["X-Seq"], headers["X-Width"], headers["X-Height"]) == ("4", "4", "32", "24")
    assert '"labels": ["mug"]' in headers["X-Detections"]
    assert again == 204                                                # nothing newer within frame_wait


def test_a_request_image_is_served_as_png_while_open(server):
    base = server.url.split("?")[0]
    rgb = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    server.add_request(AnnotationRequest(request_id="r-1", image=Image.rgb(rgb, seq=1)))

    async def go(http):
        got = await http.get(base + "api/requests/r-1/image", headers={"X-Token": "secret"})
        png = await got.read()
        server.withdraw("r-1", "answered")
        gone = await http.get(base + "api/requests/r-1/image", headers={"X-Token": "secret"})
        return got.status, png, gone.status

    status, png, gone = fetch(go)
    from io import BytesIO

    from PIL import Image as PILImage
    assert status == 200 and np.array_equal(np.asarray(PILImage.open(BytesIO(png))), rgb)   # lossless
    assert gone == 404


def test_the_robot_status_reaches_every_page_when_it_changed_and_a_new_page_at_once(server):
    ws_url = server.url.split("?")[0] + "ws"
    first = {"robot": {"port": "/manager/rpc", "reachable": True, "error": "", "state": "inference", "step": None,
                       "steps": None, "paused": None},
             "selector": {"port": "/WSModule/rpc", "reachable": False, "error": "not reachable"}}
    second = {**first, "selector": {"port": "/WSModule/rpc", "reachable": True, "error": "", "seen": 3, "asked": 1,
                                    "self_labelled": 2}}

    async def next_event(ws) -> dict:
        return json.loads(await asyncio.wait_for(ws.receive_str(), 5))

    async def go(http):
        h = {"X-Token": "secret"}
        async with http.ws_connect(ws_url, headers=h) as ws:
            hello = await next_event(ws)
            server.set_status(first)
            server.set_status(first)                                 # unchanged: not pushed again
            server.set_status(second)
            pushed = [await next_event(ws), await next_event(ws)]
            async with http.ws_connect(ws_url, headers=h) as late:   # a page opened now gets the latest at once
                late_hello = await next_event(late)
        return hello, pushed, late_hello

    hello, pushed, late_hello = fetch(go)
    assert hello["type"] == "state" and hello["status"] is None    # nothing polled yet
    assert pushed == [{"type": "status", "status": first}, {"type": "status", "status": second}]
    assert late_hello["type"] == "state" and late_hello["status"] == second
    assert server.stats()["served"]["status_changes"] == 2


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command to make a certificate")
def test_tls_serves_https_with_the_given_certificate(tmp_path):
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=127.0.0.1",
                    "-keyout", str(key), "-out", str(cert)], check=True, capture_output=True, timeout=60)
    s = AnnotatorServer(ServerConfig(tls_cert=str(cert), tls_key=str(key)), lambda b: (200, {}), token="t")
    try:
        assert s.start().startswith("https://127.0.0.1:")
        trust = ssl.create_default_context(cafile=str(cert))
        trust.check_hostname = False

        async def page(http):
            return (await http.get(s.url, ssl=trust)).status

        async def plain(http):
            return (await http.get(s.url.replace("https", "http"))).status
        assert fetch(page) == 200
        with pytest.raises(aiohttp.ClientError):                       # plain HTTP is not served
            fetch(plain)
    finally:
        s.stop()


def test_settings_are_checked():
    with pytest.raises(ValueError, match="tls_cert and tls_key"):
        ServerConfig(tls_cert="a.pem")
    with pytest.raises(ValueError):
        ServerConfig(port=70000)


def test_the_page_loads_only_its_own_files():
    import re

    from r1det.web.server import STATIC

    html = (STATIC / "index.html").read_text()
    refs = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert refs and all(r.startswith("/static/") for r in refs), refs        # no CDN, no other host
    assert all((STATIC / r.removeprefix("/static/")).is_file() for r in refs)
    script = (STATIC / "app.js").read_text().replace('"http://www.w3.org/2000/svg"', "")  # a name, not a host
    assert re.search(r"https?://", script) is None                       # the script fetches from its origin
