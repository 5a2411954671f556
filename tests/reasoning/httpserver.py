"""A chat-completions server on 127.0.0.1 (port 0) whose answers a test scripts in advance."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


def ok(content: str = "8", prompt_tokens: int = 50, completion_tokens: int = 2) -> dict:
    body = {"id": "x", "object": "chat.completion",
            "choices": [{"index": 0, "message": {"role": "assistant", "content": content},
                         "finish_reason": "stop"}],
            "usage": {"prompt_tokens": prompt_tokens, "completion_tokens": completion_tokens}}
    return {"status": 200, "body": json.dumps(body)}


class ChatServer:
    """``script`` is a list of responses {"status", "body", "headers", "delay", "drop"}; the
    last one repeats (``drop``: the connection is closed without an answer). Every request is recorded as (path, headers, json body)."""

    def __init__(self, script: list[dict]):
        self.script = list(script)
        self.requests: list[tuple[str, dict, dict]] = []
        #: Requests being answered right now, and the most at once (for budget tests).
        self.active = 0
        self.peak = 0
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # keep test output clean
                pass

            def do_POST(self):
                raw = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                with server._lock:
                    server.requests.append((self.path, dict(self.headers), json.loads(raw)))
                    step = server.script.pop(0) if len(server.script) > 1 else server.script[0]
                    server.active += 1
                    server.peak = max(server.peak, server.active)
                try:
                    if step.get("delay"):
                        time.sleep(step["delay"])
                finally:  # counted as done before the answer leaves, so never over-counted
                    with server._lock:
                        server.active -= 1
                if step.get("drop"):  # close the connection without an answer
                    self.close_connection = True
                    return
                body = step.get("body", "").encode()
                try:
                    self.send_response(step.get("status", 200))
                    for k, v in step.get("headers", {}).items():
                        self.send_header(k, v)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(body)))
                    self.end_headers()
                    self.wfile.write(body)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout test)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, args=(0.02,), daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def __enter__(self) -> "ChatServer":
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
