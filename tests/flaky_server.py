"""A loopback chat-completions server that can be down (HTTP 500), slow, or up, for the CLI's failure tests."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class FlakyServer:
    """Answers every chat request with ``answer`` unless ``down`` (then HTTP 500, as an overloaded vLLM).

    Attributes:
      down: answer 500 to chat requests while True.
      fail_first: answer 500 to this many chat requests, then recover.
      get_delay: seconds ``GET /models`` sleeps before answering (a hanging server).
      posts, auth: chat requests seen and their Authorization headers.
    """

    def __init__(self, answer: str):
        self.answer = answer
        self.down = False
        self.fail_first = 0
        self.get_delay = 0.0
        self.posts = 0
        self.auth: list[str | None] = []
        self.lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_GET(self):
                time.sleep(server.get_delay)
                self._send(200, {"data": [{"id": "m"}]})

            def do_POST(self):
                self.rfile.read(int(self.headers["Content-Length"]))
                with server.lock:
                    server.posts += 1
                    server.auth.append(self.headers.get("Authorization"))
                    failing = server.down or server.fail_first > 0
                    server.fail_first = max(0, server.fail_first - 1)
                if failing:
                    return self._send(500, {"error": "overloaded"})
                self._send(200, {"choices": [{"message": {"role": "assistant", "content": server.answer}}]})

            def _send(self, code, obj):
                payload = json.dumps(obj).encode()
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(payload)))
                self.end_headers()
                self.wfile.write(payload)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.port = self.httpd.server_address[1]
        self.url = f"http://127.0.0.1:{self.port}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
