"""Who may use the console (issue 21 point 4), as plain functions (no rclpy, no web framework).

* Bound to a loopback address (127.0.0.0/8, ::1, ``localhost``) the console needs no token: only this machine's
  users reach it.
* Bound to any other address, every control action and the stream need the console's token, presented as the
  ``X-Console-Token`` header, ``Authorization: Bearer <token>`` or the ``token`` query parameter (a browser's
  WebSocket cannot set headers); without it, or with a wrong one: 401.
* Every request that carries an ``Origin`` header (browsers send one with every WebSocket and every POST) must
  come from the console's own page: the origin's host and port equal the request's ``Host``; else 403.  This
  stops another web page the operator has open from driving the robot through the operator's browser.
"""
from __future__ import annotations

import hmac
import ipaddress
import secrets
from dataclasses import dataclass
from urllib.parse import urlsplit

TOKEN_HEADER = "X-Console-Token"


@dataclass(frozen=True)
class Decision:
    """ok, else the HTTP status (401 / 403) and why."""

    ok: bool
    status: int = 200
    reason: str = ""


def is_loopback(host: str) -> bool:
    """True for a loopback bind address: 127.0.0.0/8, ::1 or the name localhost."""
    host = host.strip().strip("[]")
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False   # a host name other than localhost, or 0.0.0.0 / :: (every interface)


def new_token() -> str:
    """A fresh random token (32 bytes, URL-safe text)."""
    return secrets.token_urlsafe(32)


def presented_token(headers, query) -> str:
    """The token a request presents (header, bearer or query; module docstring), '' when none."""
    t = headers.get(TOKEN_HEADER, "")
    if not t:
        auth = headers.get("Authorization", "")
        if auth.lower().startswith("bearer "):
            t = auth[7:].strip()
    return t or query.get("token", "")


def same_origin(origin: str, host_header: str) -> bool:
    """Whether an Origin header (scheme://host[:port]) names the console itself (the request's Host)."""
    try:
        parts = urlsplit(origin)
    except ValueError:
        return False
    if parts.scheme not in ("http", "https") or not parts.netloc:
        return False
    return parts.netloc.lower() == host_header.strip().lower()


def authorize(bind_host: str, token: str, headers, query) -> Decision:
    """The rule of the module docstring for one request to a control action or the stream.

    bind_host: the address the console listens on; token: the console's token ('' allowed only on loopback);
    headers, query: mappings of the request's headers and query parameters."""
    origin = headers.get("Origin")
    if origin is not None and not same_origin(origin, headers.get("Host", "")):
        return Decision(False, 403, f"cross-origin request from {origin!r} refused")
    if is_loopback(bind_host):
        return Decision(True)
    if not token:
        return Decision(False, 401, "console bound outside loopback without a token")
    given = presented_token(headers, query)
    if not given or not hmac.compare_digest(given.encode(), token.encode()):
        return Decision(False, 401, "missing or wrong console token")
    return Decision(True)
