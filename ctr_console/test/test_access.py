"""ctr_console.access: the token and origin rule (issue 21 point 4) as a plain function."""
import pytest

from ctr_console.access import authorize, is_loopback, new_token, same_origin

TOKEN = "s3cret-token"


@pytest.mark.parametrize("host,loop", [("127.0.0.1", True), ("127.3.2.1", True), ("::1", True), ("[::1]", True),
                                       ("localhost", True), ("0.0.0.0", False), ("::", False),
                                       ("10.200.1.1", False), ("192.168.0.5", False), ("example.org", False)])
def test_loopback(host, loop):
    assert is_loopback(host) is loop


def test_loopback_needs_no_token():
    assert authorize("127.0.0.1", "", {"Host": "127.0.0.1:8090"}, {}).ok


@pytest.mark.parametrize("host", ["0.0.0.0", "10.200.1.1"])
def test_outside_loopback_every_request_needs_the_token(host):
    h = {"Host": f"{host}:8090"}
    for headers, query in (({}, {}), ({"X-Console-Token": "wrong"}, {}), ({}, {"token": "wrong"}),
                           ({"Authorization": "Bearer nope"}, {})):
        d = authorize(host, TOKEN, {**h, **headers}, query)
        assert not d.ok and d.status == 401, (headers, query)
    for headers, query in (({"X-Console-Token": TOKEN}, {}), ({}, {"token": TOKEN}),
                           ({"Authorization": f"Bearer {TOKEN}"}, {})):
        assert authorize(host, TOKEN, {**h, **headers}, query).ok
    # no token configured outside loopback: nothing is allowed
    assert authorize(host, "", h, {"token": ""}).status == 401


def test_cross_origin_is_refused_even_with_the_token():
    h = {"Host": "10.200.1.1:8090", "X-Console-Token": TOKEN}
    assert authorize("10.200.1.1", TOKEN, {**h, "Origin": "http://10.200.1.1:8090"}, {}).ok
    for origin in ("http://evil.example", "http://10.200.1.1:8091", "null", "file://", "ftp://10.200.1.1:8090"):
        d = authorize("10.200.1.1", TOKEN, {**h, "Origin": origin}, {})
        assert not d.ok and d.status == 403, origin
    assert authorize("127.0.0.1", "", {"Host": "127.0.0.1:8090", "Origin": "http://localhost:8090"}, {}).status == 403
    assert same_origin("http://127.0.0.1:8090", "127.0.0.1:8090")


def test_generated_tokens_are_long_and_fresh():
    a, b = new_token(), new_token()
    assert a != b and len(a) >= 40
