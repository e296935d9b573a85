"""A loopback OpenAI chat-completions server with scripted replies, for backend and CLI tests."""

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class FakeServer:
    """A loopback chat-completions server whose replies are scripted per request."""

    def __init__(self):
        self.script = []  # items: ("ok", text) | ("status", code) | ("malformed", body) | ("sleep", seconds)
        self.reply = None  # or body -> text: the answer chosen from the request (the script is not read)
        self.requests = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_GET(self):
                self._send(200, json.dumps({"data": []}).encode())

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                server.requests.append(dict(body=body, auth=self.headers.get("Authorization")))
                if server.reply is not None:
                    return self._send(200, json.dumps({"choices": [{"message": {"role": "assistant", "content": server.reply(body)}}]}).encode())
                kind, val = server.script.pop(0) if len(server.script) > 1 else server.script[0]
                if kind == "sleep":
                    time.sleep(val)
                    kind, val = "ok", "late"
                if kind == "status":
                    return self._send(val, b'{"error": "boom"}')
                if kind == "malformed":
                    return self._send(200, val.encode())
                self._send(200, json.dumps({"choices": [{"message": {"role": "assistant", "content": val}}]}).encode())

            def _send(self, code, payload):
                try:
                    self.send_response(code)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(payload)))
                    self.end_headers()
                    self.wfile.write(payload)
                except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout tests)
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()  # the listening socket too (left open, it is a ResourceWarning at exit)
