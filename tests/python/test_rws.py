"""pliant.rws against a fake RWS 1.0 controller on 127.0.0.1 with HTTP digest authentication."""

import hashlib
import http.server
import secrets
import threading
import time
import urllib.parse
import urllib.request

import numpy as np
import pytest

from pliant.rws import RwsAuthError, RwsClient, RwsError, RwsTimeout, parse_spans

REALM = "validusers@robapi.abb"
USER, PASSWORD = "Default User", "robotics"


def md5(s: str) -> str:
    return hashlib.md5(s.encode()).hexdigest()


def jointtarget(values):
    spans = "".join(f'<span class="{k}">{v}</span>' for k, v in values.items())
    return ('<?xml version="1.0" encoding="utf-8"?><html xmlns="http://www.w3.org/1999/xhtml"><head>'
            '<title>mechunit</title></head><body><div class="state"><ul>'
            f'<li class="ms-jointtarget" title="ROB_L">{spans}</li></ul></div></body></html>')


class FakeController:
    """Digest auth (MD5, qop=auth) on every request without the session cookie; the RWS paths
    pliant.rws uses; records what it received."""

    def __init__(self):
        self.requests = []
        self.challenges = 0
        self.exec_state = "stopped"
        self.delay = 0.0
        self.session = secrets.token_hex(8)
        self.joints = {
            "ROB_L": {"rax_1": "0.5", "rax_2": "-130", "rax_3": "30", "rax_4": "0", "rax_5": "40", "rax_6": "1",
                      "eax_a": "135", "eax_b": "9E+09", "eax_c": "9E+09", "eax_d": "9E+09", "eax_e": "9E+09",
                      "eax_f": "9E+09"},
            "ROB_R": {"rax_1": "-0.5", "rax_2": "-130", "rax_3": "30", "rax_4": "0", "rax_5": "40", "rax_6": "-1",
                      "eax_a": "-135", "eax_b": "9E+09", "eax_c": "9E+09", "eax_d": "9E+09", "eax_e": "9E+09",
                      "eax_f": "9E+09"},
        }
        fake = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def authorized(self) -> bool:
                if f"-http-session-={fake.session}" in self.headers.get("Cookie", ""):
                    return True
                auth = self.headers.get("Authorization", "")
                if not auth.startswith("Digest "):
                    return False
                fields = dict(urllib.request.parse_keqv_list(urllib.request.parse_http_list(auth[7:])))
                ha1 = md5(f"{USER}:{REALM}:{PASSWORD}")
                ha2 = md5(f"{self.command}:{fields.get('uri', '')}")
                want = md5(f"{ha1}:{fields.get('nonce')}:{fields.get('nc')}:{fields.get('cnonce')}:auth:{ha2}")
                return fields.get("username") == USER and fields.get("response") == want

            def reply(self, status, body="", cookie=False):
                data = body.encode()
                self.send_response(status)
                if cookie:
                    self.send_header("Set-Cookie", f"-http-session-={fake.session}; Path=/")
                self.send_header("Content-Type", "application/xhtml+xml")
                self.send_header("Content-Length", str(len(data)))
                try:
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client under test gave up first (the timeout test): nothing to tell it

            def handle_any(self):
                length = int(self.headers.get("Content-Length", 0) or 0)
                body = self.rfile.read(length).decode() if length else ""
                if not self.authorized():
                    fake.challenges += 1
                    self.send_response(401)
                    self.send_header("WWW-Authenticate",
                                     f'Digest realm="{REALM}", nonce="{secrets.token_hex(8)}", qop="auth"')
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                time.sleep(fake.delay)
                url = urllib.parse.urlsplit(self.path)
                query = dict(urllib.parse.parse_qsl(url.query))
                form = dict(urllib.parse.parse_qsl(body))
                fake.requests.append((self.command, url.path, query, form))
                new = "Cookie" not in self.headers
                if url.path == "/rw/rapid/execution" and self.command == "GET":
                    return self.reply(200, f'<html><body><span class="ctrlexecstate">{fake.exec_state}</span>'
                                           '</body></html>', cookie=new)
                if url.path == "/rw/rapid/execution" and self.command == "POST":
                    action = query.get("action")
                    if action == "start":
                        if len(form) != 6:
                            return self.reply(400, '<span class="code">-1073445879</span>'
                                                   '<span class="msg">missing parameters</span>')
                        fake.exec_state = "running"
                    elif action == "stop":
                        fake.exec_state = "stopped"
                    return self.reply(204, cookie=new)
                prefix = "/rw/motionsystem/mechunits/"
                if url.path.startswith(prefix) and url.path.endswith("/jointtarget"):
                    unit = url.path[len(prefix):-len("/jointtarget")]
                    if unit in fake.joints:
                        return self.reply(200, jointtarget(fake.joints[unit]), cookie=new)
                self.reply(400, '<html><body><span class="code">-1073442813</span>'
                                '<span class="msg">Resource not found</span></body></html>')

            do_GET = handle_any
            do_POST = handle_any

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture()
def fake():
    f = FakeController()
    yield f
    f.close()


def client(fake, **kw):
    return RwsClient("127.0.0.1", fake.port, **kw)


def test_start_stop_and_state_with_digest_auth(fake):
    rws = client(fake)
    assert rws.rapid_execution_state() == "stopped"
    rws.start_rapid()
    assert rws.rapid_execution_state() == "running"
    rws.stop_rapid()
    assert rws.rapid_execution_state() == "stopped"
    # one digest challenge, then the session cookie
    assert fake.challenges == 1
    starts = [r for r in fake.requests if r[2].get("action") == "start"]
    assert starts[0][3] == {"regain": "continue", "execmode": "continue", "cycle": "forever", "condition": "none",
                            "stopatbp": "disabled", "alltaskbytsp": "false"}
    stops = [r for r in fake.requests if r[2].get("action") == "stop"]
    assert stops[0][3] == {"stopmode": "stop", "usetsp": "normal"}


def test_joint_positions_in_chain_order(fake):
    rws = client(fake)
    left = rws.joint_target("ROB_L")
    assert left["rax_2"] == -130.0 and left["eax_a"] == 135.0 and left["eax_b"] == 9e9
    theta = rws.joint_positions()
    # chain order = ABB axes 1, 2, 7, 3, 4, 5, 6; axis 7 is eax_a
    np.testing.assert_allclose(np.degrees(theta), [0.5, -130, 135, 30, 0, 40, 1, -0.5, -130, -135, 30, 0, 40, -1])


def test_wrong_password_is_an_auth_error(fake):
    with pytest.raises(RwsAuthError, match="authentication"):
        client(fake, password="wrong").rapid_execution_state()


def test_controller_errors_carry_the_return_code(fake):
    rws = client(fake)
    with pytest.raises(RwsError) as err:
        rws.joint_target("ROB_X")
    assert err.value.status == 400 and err.value.code == "-1073442813" and "Resource not found" in str(err.value)


def test_timeouts_and_unreachable_controllers(fake):
    fake.delay = 1.0
    with pytest.raises(RwsTimeout, match="0.2 s"):
        client(fake, timeout=0.2).rapid_execution_state()
    fake.delay = 0.0
    closed = FakeController()
    port = closed.port
    closed.close()
    with pytest.raises(RwsError, match="cannot reach"):
        RwsClient("127.0.0.1", port, timeout=0.5).rapid_execution_state()
    with pytest.raises(ValueError):
        RwsClient("127.0.0.1", timeout=0)


def test_span_parser():
    assert parse_spans('<li><span class="a">1</span><span class="b"> x </span><span class="a">2</span></li>') == \
        {"a": "1", "b": "x"}
