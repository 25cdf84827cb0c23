"""Message authentication (shared/bus/auth.py) and the inbox that checks it: tags bind run,
key, sender, incarnation, challenge and payload; the wrong sender of a key and replayed
messages are refused; run secrets load from hex, raw bytes or a new 0600 file."""

from __future__ import annotations

import stat

import pytest
from support.fake_zenoh import FakeSample
from support.stats import stats_body

from archipel.coordinator.options import CoordinatorOptions
from archipel.coordinator.state import RunState
from archipel.shared.bus import keys
from archipel.shared.bus.auth import (
    AuthError,
    BusAuth,
    ReplayGuard,
    Signed,
    Signer,
    load_secret,
    new_secret,
    parse_secret,
    resolve_secret,
)
from archipel.shared.bus.codec import encode
from archipel.shared.bus.session import Inbox
from archipel.shared.errors import InputError
from archipel.shared.runconfig import RunConfig

RUN = "auth-test"
SECRET = bytes(range(32))


def control(seq: int) -> dict:
    return {"seq": seq, "command": "stop", "args": {}}


def test_a_tag_binds_run_key_sender_challenge_and_payload():
    auth = BusAuth(RUN, SECRET)
    key, payload, inc = keys.control(RUN), b"payload", b"\x01" * 8
    att = auth.sign("coordinator", inc, key, payload)
    assert auth.verify(key, payload, att) == ("coordinator", inc, bytes(8))
    forged = [
        (key, b"payloaD", att),  # another payload
        (keys.topology(RUN), payload, att),  # another key
        (key, payload, att.replace(b"coordinator", b"coordinatoR")),  # another sender
        (key, payload, att[:1] + b"\x02" * 8 + att[9:]),  # another incarnation
        (key, payload, att[:-1] + bytes([att[-1] ^ 1])),  # a flipped tag bit
        (key, payload, None),  # no tag
        (key, payload, att[:20]),  # cut short
    ]
    for k, p, a in forged:
        with pytest.raises(AuthError) as e:
            auth.verify(k, p, a)
        assert e.value.reason == "unauthenticated"
    for other in (BusAuth("other-run", SECRET), BusAuth(RUN, new_secret())):
        with pytest.raises(AuthError):
            other.verify(key, payload, att)
    chal = b"\x07" * 8
    reply = auth.sign("coordinator", inc, key, payload, chal)
    assert auth.verify(key, payload, reply, chal).challenge == chal
    with pytest.raises(AuthError):
        auth.verify(key, payload, reply, b"\x08" * 8)  # the reply to another query


def test_a_large_payload_checked_again_is_compared_not_trusted():
    auth = BusAuth(RUN, SECRET)
    key, big = keys.front(RUN, "1"), bytes(range(256)) * 64
    att = auth.sign("1", bytes(8), key, big)
    assert auth.verify(key, big, att).sender == "1"
    assert auth.verify(key, bytes(big), att).sender == "1"  # the same bytes: remembered
    forged = [
        (key, big[:-1] + b"x", att),  # another payload under a remembered tag
        (keys.front(RUN, "2"), big, att),  # another key
        (key, big, att.replace(b"\x011", b"\x012")),  # another sender in the header
    ]
    for k, p, a in forged:
        with pytest.raises(AuthError):
            auth.verify(k, p, a)


def test_replay_guard_wants_an_increasing_seq_per_key_sender_and_incarnation():
    g = ReplayGuard(maxsize=3)
    sa, sb = Signed("1", b"a" * 8, bytes(8)), Signed("1", b"b" * 8, bytes(8))
    assert g.fresh("k", sa, 0) and g.fresh("k", sa, 5)
    assert not g.fresh("k", sa, 5) and not g.fresh("k", sa, 4)
    assert g.fresh("k2", sa, 0)  # another key: its own order
    assert g.fresh("k", sb, 0)  # a restarted sender: a new incarnation
    assert g.fresh("k3", sa, 0) and len(g._last) == 3  # bounded


def _stats(island: str, gen: int) -> dict:
    return stats_body(island, gen, 2, evaluations=gen)


def test_an_inbox_with_auth_drops_unsigned_wrongly_signed_misattributed_and_replayed():
    auth = BusAuth(RUN, SECRET)
    inbox = Inbox("t", expect=("stats", "control"), auth=auth)
    one, coord = Signer(auth, "1"), Signer(auth, "coordinator")
    stats_key, ctl_key = keys.stats(RUN, "1"), keys.control(RUN)

    def put(key: str, payload: bytes, signer: Signer | None) -> None:
        att = signer.sign(key, payload) if signer is not None else None
        inbox.callback(FakeSample(key, payload, attachment=att))

    good = encode("stats", "1", 0, _stats("1", 0))
    put(stats_key, good, one)
    put(stats_key, good, one)  # the same message again
    put(stats_key, good, None)
    put(stats_key, good, Signer(BusAuth(RUN, new_secret()), "1"))
    put(stats_key, encode("stats", "2", 1, _stats("1", 1)), Signer(auth, "2"))  # 2 as 1
    put(ctl_key, encode("control", "1", 2, control(0)), one)  # an island's control
    put(ctl_key, encode("control", "coordinator", 0, control(0)), coord)
    put(stats_key, encode("stats", "1", 3, _stats("1", 3)), one)
    got = inbox.drain()
    assert [(m.kind, m.sender, m.seq) for m in got] == [
        ("stats", "1", 0),
        ("control", "coordinator", 0),
        ("stats", "1", 3),
    ]
    assert inbox.dropped == {"replayed": 1, "unauthenticated": 2, "wrong_sender": 2}


def test_secrets_load_from_hex_or_raw_and_a_missing_file_is_created_0600(tmp_path, monkeypatch):
    monkeypatch.delenv("ARCHIPEL_SECRET", raising=False)
    hexed, raw, new = tmp_path / "hex", tmp_path / "raw", tmp_path / "new"
    hexed.write_text(SECRET.hex() + "\n")
    raw.write_bytes(b"\xff" * 40)
    assert load_secret(hexed) == (SECRET, False)
    assert load_secret(raw) == (b"\xff" * 40, False)
    with pytest.raises(InputError, match="no such file"):
        load_secret(new)
    secret, created = load_secret(new, create=True)
    assert created and len(secret) == 32 and load_secret(new) == (secret, False)
    assert stat.S_IMODE(new.stat().st_mode) == 0o600
    assert load_secret(None) == (None, False)
    monkeypatch.setenv("ARCHIPEL_SECRET", SECRET.hex())
    assert load_secret(None) == (SECRET, False)
    for bad in ("abc", "zz" * 32, ""):
        with pytest.raises(InputError, match="not a run secret"):
            parse_secret(bad, "X")
    monkeypatch.delenv("ARCHIPEL_SECRET")
    with pytest.raises(InputError, match="--insecure"):
        resolve_secret(None, False, tls=False)
    assert resolve_secret(None, True, tls=False) == (None, None)
    assert resolve_secret(None, False, tls=True) == (None, None)


def test_the_run_state_ignores_and_counts_ids_it_did_not_admit():
    cfg = RunConfig(problem={"kind": "builtin", "name": "dtlz2", "n_obj": 3}, population=8)
    st = RunState(CoordinatorOptions(run="r", config=cfg, expected=2), 0.0)
    assert st.member("0", "token") and st.member("1", "stats")
    assert not st.member("2", "token") and not st.member("999", "front")
    assert st.drops == {"non_member": 2, "non_member_token": 1, "non_member_front": 1}
    assert st.assign_ids(3, "h", 1) == ["0", "1", "2"] and st.member("2", "token")
    st.admit("7")
    assert st.member("7", "checkpoint")
