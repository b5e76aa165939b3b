"""One end of a framed byte link, transport-agnostic (runs on MicroPython and CPython).

write is any callable taking bytes (machine.UART.write, serial.Serial.write, a pty's os.write).
"""

from protocol.framing import MAX_FRAME, FrameDecoder, encode_into
from protocol.schema import F_FINGERPRINT, FAULT, FINGERPRINT, HEARTBEAT

_FP = 0  # heartbeat field indices
_NODE = 1


class Link:
    """Sends frames with a running sequence number; decodes incoming bytes; checks the peer.

    peer_ok is True once a heartbeat with our fingerprint arrived and False after one with
    another fingerprint (foreign holds it); peer_node is the NODE_* that sent it.
    """

    def __init__(self, write, node, fingerprint=FINGERPRINT):
        self._write = write
        self._tx = bytearray(MAX_FRAME)
        self._seq = 0
        self.node = node
        self.fingerprint = fingerprint
        self.decoder = FrameDecoder()
        self.peer_ok = False
        self.peer_node = 0
        self.foreign = 0
        self.mismatches = 0
        self.sent = 0

    def send(self, msg_id, values):
        """Encode and write one frame; returns its sequence number (0-255); raises
        protocol.codec.CodecError for a bad value."""
        seq = self._seq
        n = encode_into(self._tx, msg_id, seq, values)
        self._seq = (seq + 1) & 0xFF
        self._write(bytes(self._tx[:n]))
        self.sent += 1
        return seq

    def heartbeat(self, uptime_ms, state):
        """Send our heartbeat (fingerprint, node, uptime in ms, node state)."""
        self.send(HEARTBEAT, (self.fingerprint, self.node, int(uptime_ms) & 0xFFFFFFFF, state))

    def receive(self, data):
        """Messages in data as (msg_id, seq, values); heartbeats update peer_ok and are returned too."""
        msgs = self.decoder.feed(data)
        for msg_id, _seq, values in msgs:
            if msg_id == HEARTBEAT:
                self.peer_node = values[_NODE]
                if values[_FP] == self.fingerprint:
                    self.peer_ok = True
                else:
                    self.peer_ok = False
                    self.foreign = values[_FP]
                    self.mismatches += 1
        return msgs

    def poll(self, port):
        """Messages waiting on port (anything with any() and read(n), such as machine.UART)."""
        n = port.any()
        if n:
            data = port.read(n)
            if data:
                return self.receive(data)
        return []

    def peer_fault(self):
        """1 << F_FINGERPRINT while the peer speaks another protocol version, else 0."""
        return (1 << F_FINGERPRINT) if (self.mismatches and not self.peer_ok) else 0

    def mismatch_text(self):
        """Human explanation of a fingerprint mismatch."""
        return (
            "peer node %d speaks protocol 0x%08x but we speak 0x%08x: flash the boards and "
            "install the Pi from the same version"
            % (self.peer_node, self.foreign, self.fingerprint)
        )


class FaultReporter:
    """Sends one FAULT message each time a bit of a node's fault mask rises; counts per code."""

    def __init__(self, link, node):
        self._link = link
        self._node = node
        self._reported = 0
        self.counts = [0] * 16

    def update(self, mask, detail=0):
        """Report the bits of mask (1 << F_*) that were clear at the previous call."""
        new = mask & ~self._reported
        if new:
            for code in range(16):
                if new & (1 << code):
                    self.counts[code] += 1
                    self._link.send(FAULT, (code, self._node, detail & 0x7FFFFFFF,
                                            self.counts[code] & 0xFFFF))  # fmt: skip
        self._reported = mask
