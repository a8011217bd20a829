"""A video stream on 127.0.0.1: MJPEG over HTTP (``multipart/x-mixed-replace``).

``GET /stream.mjpg`` sends every new frame as one part of a ``multipart/x-mixed-replace`` response
(the format of IP cameras and ``mjpg-streamer``), which ``cv2.VideoCapture(url)`` opens with its
FFmpeg backend and browsers show in an ``<img>``; ``GET /frame.jpg`` is the newest frame alone.
Each part carries ``X-Timestamp`` (the frame's monotonic render time [s]) and ``X-Frame`` (its
number). A server may carry several named streams (one per camera of a network): ``GET
/<name>/stream.mjpg`` and ``/<name>/frame.jpg``; the plain paths are the first stream's. A slow client skips frames instead of queueing them: each client is sent the newest frame
whenever it is ready for one.
"""

from __future__ import annotations

import contextlib
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from pixelpath.errors import TransportError

__all__ = ["BOUNDARY", "MjpegServer"]

BOUNDARY = "pixelpathframe"


class _Frames:
    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.jpeg: bytes | None = None
        self.number = 0
        self.t_s = 0.0
        self.closed = False


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    protocol_version = "HTTP/1.0"
    # TCP_NODELAY: a frame's last partial segment must not wait for the client's delayed ACK
    # (up to 40 ms on Linux; the console's socket had the same delay)
    disable_nagle_algorithm = True

    def log_message(self, format: str, *args: Any) -> None:  # quiet
        pass

    def do_GET(self) -> None:
        path = self.path.split("?", 1)[0]
        channels = self.server.channels
        frames = self.server.frames
        head, _, tail = path.lstrip("/").partition("/")
        if tail and head in channels:
            frames, path = channels[head], "/" + tail
        if path == "/stream.mjpg":
            self._stream(frames)
        elif path == "/frame.jpg":
            with frames.cond:
                frames.cond.wait_for(lambda: frames.jpeg is not None or frames.closed, timeout=5.0)
                jpeg = frames.jpeg
            if jpeg is None:
                self.send_error(503, "no frame yet")
                return
            self.send_response(200)
            self.send_header("Content-Type", "image/jpeg")
            self.send_header("Content-Length", str(len(jpeg)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(jpeg)
        elif path == "/":
            body = b'<html><body><img src="/stream.mjpg"></body></html>'
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
        else:
            self.send_error(404)

    def _stream(self, frames: _Frames) -> None:
        self.send_response(200)
        self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        seen = -1

        def fresh() -> bool:
            return frames.number != seen or frames.closed

        with contextlib.suppress(OSError):  # the client went away
            while True:
                with frames.cond:
                    frames.cond.wait_for(fresh, timeout=1.0)
                    if frames.closed:
                        return
                    if frames.number == seen or frames.jpeg is None:
                        continue
                    jpeg, seen, t_s = frames.jpeg, frames.number, frames.t_s
                head = (
                    f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n"
                    f"X-Timestamp: {t_s:.6f}\r\nX-Frame: {seen}\r\n\r\n"
                ).encode("ascii")
                self.wfile.write(head + jpeg + b"\r\n")
                self.wfile.flush()


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    frames: _Frames
    channels: dict[str, _Frames]


class MjpegServer:
    """Serves the newest JPEG frame as an MJPEG stream on ``host:port`` (0: a free port).

    Examples
    --------
    >>> server = MjpegServer("127.0.0.1", 0)
    >>> server.url.startswith("http://127.0.0.1:") and server.url.endswith("/stream.mjpg")
    True
    >>> server.close()

    ``channels`` names several streams (``/<name>/stream.mjpg``; the first is also the plain one):

    >>> server = MjpegServer("127.0.0.1", 0, channels=["left", "right"])
    >>> server.channel_url("right").endswith("/right/stream.mjpg")
    True
    >>> server.close()
    """

    def __init__(
        self, host: str = "127.0.0.1", port: int = 0, *, channels: list[str] | tuple[str, ...] = ()
    ) -> None:
        try:
            self._server = _Server((host, port), _Handler)
        except OSError as exc:
            raise TransportError(
                f"lab stream: cannot listen on {host}:{port}: {exc.strerror or exc}"
            ) from None
        named = {str(c): _Frames() for c in channels}
        self._server.channels = named
        self._server.frames = next(iter(named.values())) if named else _Frames()
        self.host = host
        self.port = int(self._server.server_address[1])
        self._thread = threading.Thread(
            target=self._server.serve_forever, kwargs={"poll_interval": 0.1}, daemon=True
        )
        self._thread.start()

    @property
    def url(self) -> str:
        """The stream's URL (``http://HOST:PORT/stream.mjpg``)."""
        return f"http://{self.host}:{self.port}/stream.mjpg"

    @property
    def frame_url(self) -> str:
        return f"http://{self.host}:{self.port}/frame.jpg"

    def channel_url(self, channel: str) -> str:
        """The stream URL of a named channel (``http://HOST:PORT/<channel>/stream.mjpg``)."""
        return f"http://{self.host}:{self.port}/{channel}/stream.mjpg"

    @property
    def frames_published(self) -> int:
        return self._server.frames.number

    def publish(self, jpeg: bytes, t_s: float, channel: str | None = None) -> None:
        """Make ``jpeg`` the newest frame (of ``channel``; every client gets it when it is ready)."""
        frames = self._server.frames if channel is None else self._server.channels[channel]
        with frames.cond:
            frames.jpeg = jpeg
            frames.t_s = t_s
            frames.number += 1
            frames.cond.notify_all()

    def close(self) -> None:
        """Stop serving; open streams end."""
        for frames in {
            id(f): f for f in [self._server.frames, *self._server.channels.values()]
        }.values():
            with frames.cond:
                frames.closed = True
                frames.cond.notify_all()
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=2.0)
