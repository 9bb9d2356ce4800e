"""The tokens file of per-client owners (server/http.py: load_tokens, token_owners) and the bearer
guard that maps a token to its owner: errors name the file and the line, never a token."""

from __future__ import annotations

import json
import secrets

import anyio
import pytest

from tapas_mcp.errors import ConfigError
from tapas_mcp.server.http import OWNER_SCOPE_KEY, _BearerAuth, load_tokens, require_token, token_owners

A, B = secrets.token_urlsafe(32), secrets.token_urlsafe(32)


def _file(tmp_path, text: str):
    path = tmp_path / "tokens"
    path.write_text(text)
    return path


def test_lines_and_json_give_the_same_owners(tmp_path):
    lines = _file(tmp_path, f"# team\n\nalice {A}\n  bob   {B}  \n")
    assert load_tokens(lines) == {A: "alice", B: "bob"}
    js = tmp_path / "tokens.json"
    js.write_text(json.dumps({"alice": A, "bob": [B]}))
    assert load_tokens(js) == {A: "alice", B: "bob"}
    assert token_owners(None, lines) == {A: "alice", B: "bob"}
    shared = secrets.token_urlsafe(32)
    assert token_owners(shared, lines) == {A: "alice", B: "bob", shared: "default"}


@pytest.mark.parametrize("text, where, why", [
    (f"alice {A}\nbob\n", "line 2", "two fields"),
    (f"alice {A}\nbob {B} extra\n", "line 2", "two fields"),
    (f"alice {A}\n-bob {B}\n", "line 2", "owner name"),
    ("alice short-token\n", "line 1", "32 bytes"),
    (f"alice {A}\nbob {A}\n", "line 2", "also the token of owner 'alice'"),
    ("# nothing\n", "names no token", ""),
    ('{"alice": 5}', "entry 'alice'", "32 bytes"),
    ('["x"]', "not an object", ""),
    ('{"alice": ', "not valid JSON", ""),
])
def test_a_bad_file_names_the_line_and_never_echoes_a_token(tmp_path, text, where, why):
    with pytest.raises(ConfigError) as exc:
        load_tokens(_file(tmp_path, text))
    said = exc.value.message + (exc.value.hint or "")
    assert where in said and why in said, said
    assert A not in said and "short-token" not in said


def test_a_missing_file_and_a_shared_token_used_by_an_owner_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="cannot read the tokens file"):
        load_tokens(tmp_path / "absent")
    with pytest.raises(ConfigError, match="also the token of owner 'alice'") as exc:
        token_owners(A, _file(tmp_path, f"alice {A}\n"))
    assert A not in exc.value.message
    require_token("0.0.0.0", {A: "alice"})  # a tokens file is enough for a non-loopback bind
    with pytest.raises(ConfigError):
        require_token("0.0.0.0", {})


def _owner_seen(guard: _BearerAuth, header: bytes):
    """The owner the guarded app sees for ``header`` (a forged scope key is overwritten), or the
    status the guard answered with."""
    seen, sent = {}, []

    async def app(scope, receive, send):
        seen["owner"] = scope.get(OWNER_SCOPE_KEY)

    async def send(message):
        sent.append(message)

    guard.app = app
    anyio.run(guard, {"type": "http", "headers": [(b"authorization", header)], OWNER_SCOPE_KEY: "forged"}, None, send)
    return sent[0]["status"] if sent else seen["owner"]


def test_the_guard_puts_the_tokens_owner_in_the_scope_and_refuses_others():
    guard = _BearerAuth(None, {A: "alice", B: "bob"})
    for token, owner in ((A, "alice"), (B, "bob")):
        assert _owner_seen(guard, f"Bearer {token}".encode()) == owner
    for bad in (b"", b"Bearer ", f"Bearer {A}x".encode(), f"bearer {A}".encode(), A.encode()):
        assert _owner_seen(guard, bad) == 401
    assert _owner_seen(_BearerAuth(None, A), f"Bearer {A}".encode()) == "default"  # today's one shared token
