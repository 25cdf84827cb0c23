"""A short-lived bus client for the CLI: ask a run's coordinator for status, config or a
command, retrying until a timeout (routes to a queryable take a moment to appear after a
session opens)."""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from typing import Any

import zenoh

from archipel.shared.bus import codec
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.auth import Signer, run_auth
from archipel.shared.bus.schema import DecodeError
from archipel.shared.bus.session import (
    close_session,
    make_config,
    open_session,
    query,
    token_alive,
    zenoh_error,
)
from archipel.shared.errors import ArchipelError, InputError, Unreachable

__all__ = ["BadEndpoint", "BadReply", "NoAnswer", "RunClient"]

ALIVE_CHECK_S = 1.0  # seconds to look for a running island's liveliness token


class NoAnswer(Unreachable):
    """Nothing answered within the timeout."""


class BadReply(ArchipelError):
    """The coordinator answered with an error (e.g. a refused request) or garbage."""


class BadEndpoint(InputError):
    """zenoh refused the endpoints or the session settings."""


class RunClient:
    """Queries on one run's coordinator over one session (a context manager). With the run
    ``secret`` every query is signed and only replies the coordinator signed are taken."""

    def __init__(
        self,
        connect: list[str],
        run: str,
        mode: str = "peer",
        timeout: float = 5.0,
        *,
        secret: bytes | None = None,
    ):
        self.connect = connect
        self.run = bus_keys.check_name(run, "run name")
        self.mode = mode
        self.timeout = timeout
        self.session: zenoh.Session | None = None
        self._seq = 0
        self.sender = _safe(f"ctl-{socket.gethostname()}-{os.getpid()}")[:64]
        auth = run_auth(self.run, secret)
        self.signer = Signer(auth, self.sender) if auth is not None else None

    def __enter__(self) -> RunClient:
        where = ", ".join(self.connect)
        try:
            cfg = make_config(self.mode, connect=self.connect, extra=_short_lived(self.timeout))
            self.session = open_session(cfg)
        except ValueError as e:  # a bad zenoh config file, an endpoint without a protocol
            raise BadEndpoint(str(e)) from None
        except zenoh.ZError as e:
            why = zenoh_error(e)
            if "Unable to connect" in why:  # client mode: no router answered
                raise NoAnswer(f"nothing answered on {where}: {why}") from None
            raise BadEndpoint(f"cannot open a zenoh session on {where}: {why}") from None
        return self

    def __exit__(self, *exc: object) -> None:
        if self.session is not None:
            close_session(self.session)
            self.session = None

    def _ask(
        self,
        key: str,
        expect: str | tuple[str, ...],
        request: Callable[[], bytes] | None = None,
        timeout: float | None = None,
    ):
        """The replies to a query on ``key`` within ``timeout`` (else the client's);
        ``request`` makes each attempt's payload (a new seq each, so a retry is not taken
        for a replay)."""
        assert self.session is not None
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            left = deadline - time.monotonic()
            try:
                replies = query(
                    self.session,
                    key,
                    request=request() if request is not None else None,
                    expect=expect,
                    timeout=max(0.2, min(2.0, left)),
                    signer=self.signer,
                )
            except DecodeError as e:
                raise BadReply(f"the coordinator's reply on {key} is not valid: {e}") from None
            except ValueError as e:  # an error reply; zenoh's own "Timeout" means: try again
                if "Timeout" not in str(e):
                    raise BadReply(str(e)) from None
                replies = []
            if replies:
                return replies
            if time.monotonic() >= deadline:
                raise NoAnswer(
                    f"no coordinator answered on {', '.join(self.connect)} for run {self.run!r} "
                    f"within {self.timeout:g} s ({self._reachable()})"
                )
            time.sleep(0.1)

    def _reachable(self) -> str:
        """Why nothing answered, as far as the session can tell."""
        assert self.session is not None
        info = self.session.info
        if list(info.routers_zid()) or list(info.peers_zid()):
            return f"the endpoint is up, but no coordinator serves run {self.run!r} there"
        return "nothing is reachable there: is the endpoint right, is the run up?"

    def status(self, timeout: float | None = None) -> dict[str, Any]:
        """The coordinator's status map (waiting ``timeout`` s, else the client's)."""
        key = bus_keys.coordinator_status(self.run)
        return self._ask(key, "status", timeout=timeout)[0].body["status"]

    def config(self) -> dict[str, Any]:
        """The run configuration map."""
        return self._ask(bus_keys.config(self.run), ("config", "checkpoint"))[0].body["config"]

    def island_running(self, island: str, wait: float = ALIVE_CHECK_S) -> bool:
        """Whether ``island`` of the run holds its liveliness token now: as this session
        sees it within ``wait`` seconds, or as the coordinator does (a new peer may not have
        met the island yet; a session whose access control forbids the status, after its
        timeout, says no)."""
        assert self.session is not None
        if token_alive(self.session, bus_keys.alive_island(self.run, island), wait):
            return True
        try:  # an island's credentials may not read the status (access control): no answer
            islands = self.status().get("islands", [])
        except NoAnswer:
            return False
        return any(i.get("id") == island and i.get("alive") for i in islands)

    def command(
        self, command: str, args: dict[str, Any] | None = None, target: list[str] | None = None
    ) -> dict[str, Any]:
        """Send a command; returns the reply body (ok, message, seq)."""
        body: dict[str, Any] = {"command": command, "args": args or {}}
        if target:
            body["target"] = target

        def request() -> bytes:
            self._seq += 1
            return codec.encode("command", self.sender, self._seq - 1, body)

        return self._ask(bus_keys.coordinator_command(self.run), "command_reply", request)[0].body


def _short_lived(timeout: float) -> dict[str, Any]:
    """Session settings that keep a client within its timeout: it connects only to the
    endpoints it was given (gossip would connect it to every island too, and closing a
    session waits for a handshake with a frozen one: 10 s), and gives up a handshake (with a
    frozen coordinator, say) within ``timeout`` (not less: a starved coordinator may take
    seconds to answer one)."""
    return {
        "scouting/gossip/autoconnect": {"router": [], "peer": []},
        "transport/unicast/open_timeout": int(1000 * timeout),
    }


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_.-" else "-" for c in name) or "ctl"
