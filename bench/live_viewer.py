"""A Foxglove viewer for benchmarks: subscribes to every channel and reads as fast as it can (host).

    python -m bench.live_viewer PORT      (prints "subscribed", then at SIGTERM the messages received)

Speaks the Foxglove WebSocket protocol with the `websockets` package, in a process of its own as a
real viewer on another machine would be (a thread would compete for the supervisor's GIL).
"""

import asyncio
import json
import os
import signal
import subprocess
import sys

_stop = False


def _on_term(*_):
    global _stop
    _stop = True


async def _run(port):
    import websockets

    uri = "ws://127.0.0.1:%d" % port
    protos = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
    messages = 0
    async with websockets.connect(uri, subprotocols=protos, max_size=None) as ws:
        n = 0
        while not _stop:
            try:
                raw = await asyncio.wait_for(ws.recv(), 0.1)
            except TimeoutError:
                continue
            if isinstance(raw, bytes):
                messages += 1
                continue
            msg = json.loads(raw)
            if msg.get("op") == "advertise":
                subs = []
                for ch in msg["channels"]:
                    n += 1
                    subs.append({"id": n, "channelId": ch["id"]})
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                print("subscribed", flush=True)
    return messages


class Viewer:
    """The viewer process on ws://127.0.0.1:port; stop() returns the data messages it received."""

    def __init__(self, port):
        # at nice 19: on the robot the viewer is a laptop, not a competitor for the Pi's cores
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "bench.live_viewer", str(port)],
            stdout=subprocess.PIPE,
            text=True,
            preexec_fn=lambda: os.nice(19),
        )
        line = self.proc.stdout.readline()
        if line.strip() != "subscribed":
            self.proc.kill()
            raise RuntimeError("the live view did not advertise its channels")

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        out, _err = self.proc.communicate(timeout=10)
        return int(out.split()[-1])


if __name__ == "__main__":
    signal.signal(signal.SIGTERM, _on_term)
    print(asyncio.run(_run(int(sys.argv[1]))), flush=True)
