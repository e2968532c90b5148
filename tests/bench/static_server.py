"""A static HTTP server standing in for the live view in the rig bench's control conditions.

It answers the page's two requests with fixed replies: ``/frame...`` with ``frame_bytes``
random bytes (about the view's JPEG), anything else with a short JSON state. Run as
``python -m tests.bench.static_server FRAME_BYTES`` it serves from a process of its own,
prints its port and stops when its stdin ends; :func:`start` serves from a thread of the
caller's process instead.
"""

from __future__ import annotations

import http.server
import os
import sys
import threading

_STATE = b'{"history_end": 0}'


def start(frame_bytes: int) -> http.server.ThreadingHTTPServer:
    """Serve on ``127.0.0.1`` (a free port: ``server.server_address[1]``) from a daemon
    thread; stop with ``server.shutdown(); server.server_close()``.

    Parameters
    ----------
    frame_bytes : int
        Size of the frame reply, bytes, >= 0.

    Raises
    ------
    ValueError
        If ``frame_bytes`` is negative or not an integer.
    """
    if isinstance(frame_bytes, bool) or not isinstance(frame_bytes, int) or frame_bytes < 0:
        raise ValueError(f"frame_bytes must be an integer >= 0, got {frame_bytes!r}")
    frame = os.urandom(frame_bytes)

    class Handler(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args: object) -> None:
            return

        def do_GET(self) -> None:
            body = frame if self.path.startswith("/frame") else _STATE
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, name="static-server", daemon=True).start()
    return server


def main(argv: list[str]) -> int:
    """Serve ``argv[0]``-byte frames until stdin ends; print the port first."""
    server = start(int(argv[0]))
    print(server.server_address[1], flush=True)
    sys.stdin.read()  # until stdin ends: the parent closed it, or died
    server.shutdown()
    server.server_close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
