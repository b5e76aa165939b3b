"""Python client of the supervisor's API, for robot programs (host).

from pi.client import Client
bot = Client()                      # 127.0.0.1:5006
bot.velocity(200, 0, 0)             # body frame, mm/s, mm/s, rad/s; renew within 0.5 s
bot.velocity(0, 150, 0, frame="table")
print(bot.pose())                   # {'x_mm': ..., 'y_mm': ..., 'theta_rad': ..., 'cov': ..., 'flags': ...}
for pose in bot.subscribe(50): ...  # pose updates at 50 Hz
bot.lift("height", 120); bot.gripper("close"); bot.estop()
"""

import json
import socket


class ApiError(RuntimeError):
    """The supervisor refused a request; the message says why."""


class Client:
    def __init__(self, host="127.0.0.1", port=5006, timeout=2.0):
        self.sock = socket.create_connection((host, port), timeout=timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # no Nagle stall
        self._buf = b""

    def close(self):
        self.sock.close()

    def _line(self):
        while b"\n" not in self._buf:
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("supervisor closed the connection")
            self._buf += data
        line, self._buf = self._buf.split(b"\n", 1)
        return json.loads(line)

    def request(self, **req):
        """Send one request; the reply dict, or ApiError if it says ok: false."""
        self.sock.sendall((json.dumps(req) + "\n").encode())
        while True:
            reply = self._line()
            if "pose" in reply and req.get("op") != "pose" and "subscribed_hz" not in reply:
                continue  # a subscription update in between
            if not reply.get("ok"):
                raise ApiError(reply.get("error", "refused"))
            return reply

    def velocity(self, vx, vy, wz, frame="body"):
        return self.request(op="velocity", vx=vx, vy=vy, wz=wz, frame=frame)

    def stop(self):
        return self.request(op="stop")

    def estop(self):
        return self.request(op="estop")

    def lift(self, mode, value=0.0):
        return self.request(op="lift", mode=mode, value=value)

    def gripper(self, preset=None, left=None, right=None):
        if preset is not None:
            return self.request(op="gripper", preset=preset)
        return self.request(op="gripper", left=left, right=right)

    def pose(self):
        return self.request(op="pose")["pose"]

    def status(self):
        return self.request(op="status")

    def subscribe(self, hz=50.0):
        """Yield pose dicts as the supervisor pushes them."""
        self.request(op="subscribe", hz=hz)
        while True:
            reply = self._line()
            if "pose" in reply:
                yield reply["pose"]
