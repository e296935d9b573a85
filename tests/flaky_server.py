"""The loopback server of tests/fake_server.py made down (HTTP 500), slow or up on demand, for the CLI's failure tests."""

from __future__ import annotations

import time

from tests.fake_server import FakeServer


class FlakyServer(FakeServer):
    """Answers every chat request with ``answer`` unless it is :attr:`down` or still has :attr:`fail_first` failures left.

    ``get_delay`` makes ``GET /models`` (the CLI's reachability probe) hang that many seconds.
    """

    def __init__(self, answer: str):
        super().__init__()
        self.answer = answer
        self.get_delay = 0.0
        self._down = False
        self.script = [("ok", answer)]
        handler = self.httpd.RequestHandlerClass
        answer_get = handler.do_GET
        server = self

        def slow_get(h):
            time.sleep(server.get_delay)
            answer_get(h)

        handler.do_GET = slow_get

    @property
    def down(self) -> bool:
        return self._down

    @down.setter
    def down(self, value: bool) -> None:
        self._down = value
        self.script = [("status", 500)] if value else [("ok", self.answer)]

    @property
    def fail_first(self) -> int:
        return sum(kind == "status" for kind, _ in self.script[:-1])

    @fail_first.setter
    def fail_first(self, n: int) -> None:
        self.script = [("status", 500)] * n + [("ok", self.answer)]

    @property
    def posts(self) -> int:
        """Chat requests received so far."""
        return len(self.requests)

    @property
    def auth(self) -> list[str | None]:
        """The Authorization header of each chat request."""
        return [r["auth"] for r in self.requests]

    @property
    def port(self) -> int:
        return self.httpd.server_address[1]
