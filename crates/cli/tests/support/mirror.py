"""A local mirror for the download tests: serves the files of one folder on 127.0.0.1 with HTTP
range requests, and can misbehave on purpose.

    python3 mirror.py DIR MODE      prints the port on its first line, then serves until killed

MODE: ok (serve every file whole), drop_once (close the first response of each file half-way, then
serve normally: a client must resume with a range request), truncate (always close half-way),
Every request is logged to stderr as `GET <path> <range or ->` so a test can see the resumes.
"""

import http.server
import os
import socketserver
import sys

ROOT, MODE = sys.argv[1], sys.argv[2]
dropped = set()


class Handler(http.server.BaseHTTPRequestHandler):
    def log_message(self, *args):
        pass

    def do_GET(self):
        path = os.path.join(ROOT, self.path.lstrip("/"))
        rng = self.headers.get("Range")
        sys.stderr.write(f"GET {self.path} {rng or '-'}\n")
        sys.stderr.flush()
        if not os.path.isfile(path):
            self.send_error(404)
            return
        data = open(path, "rb").read()
        start = 0
        if rng and rng.startswith("bytes="):
            start = int(rng[len("bytes="):].split("-")[0])
            if start >= len(data):
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{len(data)}")
                self.end_headers()
                return
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        else:
            self.send_response(200)
        body = data[start:]
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Accept-Ranges", "bytes")
        self.end_headers()
        cut = (MODE == "truncate") or (MODE == "drop_once" and self.path not in dropped)
        if cut:
            dropped.add(self.path)
            self.wfile.write(body[: len(body) // 2])
            self.wfile.flush()
            self.close_connection = True
            self.connection.shutdown(2)
            return
        self.wfile.write(body)


class Server(socketserver.ThreadingMixIn, http.server.HTTPServer):
    daemon_threads = True


srv = Server(("127.0.0.1", 0), Handler)
print(srv.server_address[1], flush=True)
srv.serve_forever()
