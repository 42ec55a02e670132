"""Optional helpers for ABB Robot Web Services (RWS 1.0, RobotWare 6): start and stop RAPID, read
joint positions. Not needed for streaming (EGM needs no RWS); handy to start the EGM program and to
check the arm positions before streaming.

Standard library only (urllib): HTTP digest authentication ("Default User" / "robotics" by
default), the controller's session cookie kept and re-sent, short timeouts, and one exception
family for every failure::

    from pliant.rws import RwsClient
    rws = RwsClient("192.168.125.1")
    rws.start_rapid()
    theta = rws.joint_positions()      # (14,) rad, pliant's chain order
    rws.stop_rapid()

RWS 2.0 (RobotWare 7, HTTPS and Basic auth) is a different API and is not covered.
"""

from __future__ import annotations

import http.cookiejar
import socket
import urllib.error
import urllib.parse
import urllib.request
from html.parser import HTMLParser

import numpy as np

__all__ = ["RwsClient", "RwsError", "RwsAuthError", "RwsTimeout", "parse_spans"]

DEFAULT_USER = "Default User"
DEFAULT_PASSWORD = "robotics"


class RwsError(Exception):
    """An RWS request failed. status: the HTTP status (None without a response); code: the
    RobotWare return code from the error body, if any."""

    def __init__(self, message: str, status: int | None = None, code: str | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.code = code


class RwsAuthError(RwsError):
    """The controller refused the user name or password (HTTP 401)."""


class RwsTimeout(RwsError):
    """The controller did not answer within the timeout."""


class _SpanParser(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.values: dict[str, str] = {}
        self._open: str | None = None
        self._text: list[str] = []

    def handle_starttag(self, tag, attrs):
        if tag == "span":
            cls = dict(attrs).get("class")
            self._open, self._text = cls, []

    def handle_data(self, data):
        if self._open is not None:
            self._text.append(data)

    def handle_endtag(self, tag):
        if tag == "span" and self._open is not None:
            self.values.setdefault(self._open, "".join(self._text).strip())
            self._open = None


def parse_spans(xhtml: str) -> dict[str, str]:
    """{class: text} of the ``<span class="...">text</span>`` elements of an RWS 1.0 XHTML
    answer (first occurrence of each class), which is how RWS returns values."""
    p = _SpanParser()
    p.feed(xhtml)
    p.close()
    return p.values


class RwsClient:
    """A small RWS 1.0 client.

    host, port: the controller (the YuMi service port is 192.168.125.1, port 80).
    timeout: seconds per request (RWS answers in well under a second; motors-on takes longer).
    """

    def __init__(self, host: str = "192.168.125.1", port: int = 80, username: str = DEFAULT_USER,
                 password: str = DEFAULT_PASSWORD, timeout: float = 1.0) -> None:
        if not timeout > 0:
            raise ValueError(f"timeout must be positive (s), got {timeout}")
        self.base = f"http://{host}:{int(port)}"
        self.timeout = float(timeout)
        passwords = urllib.request.HTTPPasswordMgrWithDefaultRealm()
        passwords.add_password(None, self.base, username, password)
        self.cookies = http.cookiejar.CookieJar()
        self._opener = urllib.request.build_opener(
            urllib.request.HTTPDigestAuthHandler(passwords),
            urllib.request.HTTPCookieProcessor(self.cookies),
        )

    # -- transport ------------------------------------------------------------------------------
    def _request(self, method: str, path: str, query: dict | None = None, form: dict | None = None) -> tuple[int, str]:
        url = self.base + path
        if query:
            url += "?" + urllib.parse.urlencode(query)
        data = urllib.parse.urlencode(form).encode() if form is not None else None
        req = urllib.request.Request(url, data=data, method=method)
        if data is not None:
            req.add_header("Content-Type", "application/x-www-form-urlencoded")
        try:
            with self._opener.open(req, timeout=self.timeout) as resp:
                return resp.status, resp.read().decode("utf-8", "replace")
        except urllib.error.HTTPError as err:
            body = err.read().decode("utf-8", "replace") if err.fp is not None else ""
            spans = parse_spans(body) if body else {}
            detail = spans.get("msg") or err.reason
            if err.code == 401:
                raise RwsAuthError(f"RWS {method} {path}: authentication failed (user name or password)",
                                   401) from None
            raise RwsError(f"RWS {method} {path}: HTTP {err.code} {detail}", err.code, spans.get("code")) from None
        except (socket.timeout, TimeoutError) as err:
            raise RwsTimeout(f"RWS {method} {path}: no answer within {self.timeout:g} s") from err
        except urllib.error.URLError as err:
            if isinstance(err.reason, (socket.timeout, TimeoutError)):
                raise RwsTimeout(f"RWS {method} {path}: no answer within {self.timeout:g} s") from None
            raise RwsError(f"RWS {method} {path}: cannot reach {self.base}: {err.reason}") from None

    def get(self, path: str, **query) -> dict[str, str]:
        """GET path; the answer's span values."""
        _, body = self._request("GET", path, query or None)
        return parse_spans(body)

    def post(self, path: str, form: dict | None = None, **query) -> int:
        """POST a form to path; the HTTP status (204 for state changes)."""
        status, _ = self._request("POST", path, query or None, form or {})
        return status

    # -- RAPID ----------------------------------------------------------------------------------
    def rapid_execution_state(self) -> str:
        """"running" or "stopped"."""
        return self.get("/rw/rapid/execution").get("ctrlexecstate", "")

    def start_rapid(self, *, regain: str = "continue", execmode: str = "continue", cycle: str = "forever",
                    condition: str = "none", stopatbp: str = "disabled", alltaskbytsp: bool = False) -> None:
        """Start RAPID execution (the controller needs all six parameters)."""
        self.post("/rw/rapid/execution", {"regain": regain, "execmode": execmode, "cycle": cycle,
                                          "condition": condition, "stopatbp": stopatbp,
                                          "alltaskbytsp": "true" if alltaskbytsp else "false"}, action="start")

    def stop_rapid(self, stopmode: str = "stop", usetsp: str = "normal") -> None:
        """Stop RAPID execution (stopmode: cycle, instr, stop or qstop)."""
        self.post("/rw/rapid/execution", {"stopmode": stopmode, "usetsp": usetsp}, action="stop")

    def reset_program_pointer(self) -> None:
        """Move the program pointer to main."""
        self.post("/rw/rapid/execution", {}, action="resetpp")

    def rapid_symbol(self, task: str, module: str, symbol: str) -> str:
        """A RAPID variable's value as RAPID literal text, e.g. ``rws.rapid_symbol("T_ROB_L", "TRobEGM", "settings")``."""
        return self.get(f"/rw/rapid/symbol/data/RAPID/{task}/{module}/{symbol}").get("value", "")

    # -- joints ---------------------------------------------------------------------------------
    def joint_target(self, mechunit: str = "ROB_L") -> dict[str, float]:
        """A mechanical unit's joint target in degrees: rax_1..rax_6 and eax_a..eax_f (YuMi axis 7
        is eax_a; unused external axes read 9E9)."""
        spans = self.get(f"/rw/motionsystem/mechunits/{mechunit}/jointtarget")
        keys = [f"rax_{i}" for i in range(1, 7)] + [f"eax_{c}" for c in "abcdef"]
        missing = [k for k in keys[:7] if k not in spans]
        if missing:
            raise RwsError(f"RWS jointtarget of {mechunit}: the answer lacks {', '.join(missing)}")
        try:
            return {k: float(spans[k]) for k in keys if k in spans}
        except ValueError as err:
            raise RwsError(f"RWS jointtarget of {mechunit}: {err}") from None

    def joint_positions(self) -> np.ndarray:
        """Both arms' joints as pliant's (14,) vector: radians, [left 1..7, right 1..7], chain
        order (chain position 3 = ABB axis 7 = eax_a)."""
        out = []
        for unit in ("ROB_L", "ROB_R"):
            t = self.joint_target(unit)
            abb = [t["rax_1"], t["rax_2"], t["rax_3"], t["rax_4"], t["rax_5"], t["rax_6"], t["eax_a"]]
            out.extend(abb[a - 1] for a in (1, 2, 7, 3, 4, 5, 6))
        return np.radians(np.array(out))

    # -- IO signals -----------------------------------------------------------------------------
    def signal(self, name: str) -> str:
        """An IO signal's value (lvalue), e.g. the StateMachine Add-In's EGM_START_JOINT."""
        return self.get(f"/rw/iosystem/signals/{name}").get("lvalue", "")

    def set_signal(self, name: str, value) -> None:
        self.post(f"/rw/iosystem/signals/{name}", {"lvalue": str(value)}, action="set")
