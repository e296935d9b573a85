"""The loopback server of tests/flaky_server.py with a fixed latency per chat request (a served model's think time)."""

from __future__ import annotations

import time

from tests.flaky_server import FlakyServer


class LatencyServer(FlakyServer):
    """Answers every chat request ``delay`` seconds after it arrives; requests are served concurrently (one thread each)."""

    def __init__(self, answer: str, delay: float = 1.0):
        super().__init__(answer)
        self.delay = delay
        handler = self.httpd.RequestHandlerClass
        answer_post = handler.do_POST
        server = self

        def slow_post(h):
            time.sleep(server.delay)
            answer_post(h)

        handler.do_POST = slow_post
