"""Pose datagrams to one or more UDP addresses, with sequence, frame age and an HMAC (host)."""

import os
import socket
import time

from protocol import datagram


class PoseSender:
    """send(robot_pose, t_frame) for each pose; seq = a random boot epoch and a counter from 1."""

    def __init__(self, targets, key=None, clock=time.monotonic):
        self.targets = [self._addr(t) for t in targets]
        self.key = key
        self.clock = clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.epoch = int.from_bytes(os.urandom(4), "little")
        self.count = 0
        self.seq = datagram.make_seq(self.epoch, 0)
        self.sent = 0
        self.errors = 0

    @staticmethod
    def _addr(spec):
        host, _, port = spec.rpartition(":")
        if not host or not port.isdigit():
            raise ValueError("target %r: use HOST:PORT" % spec)
        return host, int(port)

    def send(self, pose, t_frame):
        """Send one RobotPose; age = now - the frame's arrival time."""
        self.count += 1
        self.seq = datagram.make_seq(self.epoch, self.count)
        age_ms = max(0.0, (self.clock() - t_frame) * 1000.0)
        data = datagram.encode_pose((pose.id, pose.x, pose.y, pose.theta, age_ms, pose.sigma_xy,
                                     pose.sigma_theta, self.seq), self.key)  # fmt: skip
        for addr in self.targets:
            try:
                self.sock.sendto(data, addr)
                self.sent += 1
            except OSError:
                self.errors += 1  # an unreachable address does not stop the others
        return data

    def close(self):
        self.sock.close()
