"""Draw the wiring of the Pi 4 and both boards as an SVG, from the boards' default settings (host).

    python -m tools.wiring [--out docs/wiring.svg]

The ESP32 pins come from the firmware's settings tables (defaults), the Pi's from PI_LINKS below, so
the picture cannot drift from the code: tests/test_install_sets.py compares the committed file with
a fresh drawing.
"""

import argparse
import os
import sys

from tools.check import board_defaults

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "docs", "wiring.svg")

# Raspberry Pi 4 header: BCM GPIO -> physical pin; what each extra UART uses (dtoverlay=uartN).
GPIO_PIN = {4: 7, 5: 29, 8: 24, 9: 21}
GND_PINS = (6, 9, 14, 20, 25, 30, 34, 39)
PI_LINKS = (  # (board, overlay, Pi TX GPIO, Pi RX GPIO, GND pin)
    ("chassis", "uart3", 4, 5, 9),
    ("lift_imu", "uart4", 8, 9, 25),
)
HEADER = {1: "3V3", 2: "5V", 4: "5V", 17: "3V3"}


def _esc(text):
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _board_rows(board, s):
    """(label, GPIO text) rows of a board's box, from its default settings."""
    if board == "chassis":
        rows = []
        for name, (a, b) in zip(("FL", "FR", "RL", "RR"), s["motor_pins"]):
            rows.append(("MC33886 %s IN1 / IN2 (5 V via shifter)" % name, "%d / %d" % (a, b)))
        rows.append(("BOOT button: maintenance", "%d" % s["maint_pin"]))
        return rows
    (la, lb), (ra, rb) = s["enc_pins"]
    return [
        ("BNO086 SDA / SCL (0x%02X)" % s["imu_addr"], "%d / %d" % (s["i2c_sda"], s["i2c_scl"])),
        ("BNO086 INT / RST", "%d / %d" % (s["imu_int"], s["imu_rst"])),
        ("DRV8801 PWM / PHASE (both)", "%d / %d" % (s["lift_pwm"], s["lift_dir"])),
        ("encoder left A / B", "%d / %d" % (la, lb)),
        ("encoder right A / B", "%d / %d" % (ra, rb)),
        ("servo left / right (MG996)", "%d / %d" % tuple(s["servo_pins"])),
    ]


def svg():
    """The drawing, as SVG text."""
    w, h = 1000, 760
    out = ['<svg xmlns="http://www.w3.org/2000/svg" width="%d" height="%d" '
           'font-family="DejaVu Sans, Arial, sans-serif" font-size="12">' % (w, h),
           '<rect width="100%" height="100%" fill="white"/>',
           '<text x="20" y="28" font-size="17" font-weight="bold">holonomic-loc wiring: '
           'Raspberry Pi 4 UART3/UART4 to the two ESP32 boards (default pins)</text>']  # fmt: skip
    # The Pi header: two columns of 20 pins.
    x0, y0, pitch = 60, 70, 26
    out.append('<rect x="%d" y="%d" width="190" height="%d" rx="8" fill="#e8f3e8" '
               'stroke="#2b6b2b"/>' % (x0 - 40, y0 - 30, 20 * pitch + 40))  # fmt: skip
    out.append('<text x="%d" y="%d" font-weight="bold">Pi 4 header</text>' % (x0 - 25, y0 - 12))
    used = {}
    legend = []
    colours = {"chassis": "#1f5fbf", "lift_imu": "#b5420f"}
    for board, overlay, tx, rx, gnd in PI_LINKS:
        used[GPIO_PIN[tx]] = (board, "GPIO%d TXD (%s)" % (tx, overlay))
        used[GPIO_PIN[rx]] = (board, "GPIO%d RXD (%s)" % (rx, overlay))
        used[gnd] = (board, "GND")
    pos = {}
    for pin in range(1, 41):
        col, row = (pin + 1) % 2, (pin - 1) // 2
        cx, cy = x0 + col * 70, y0 + row * pitch
        pos[pin] = (cx, cy)
        fill = colours[used[pin][0]] if pin in used else (
            "#333" if pin in GND_PINS else "#c00" if pin in HEADER else "#bbb")  # fmt: skip
        out.append('<circle cx="%d" cy="%d" r="7" fill="%s"/>' % (cx, cy, fill))
        out.append('<text x="%d" y="%d" font-size="9" text-anchor="middle" fill="white">%d</text>'
                   % (cx, cy + 3, pin))  # fmt: skip
    # The boards.
    boxes = {"chassis": (480, 60), "lift_imu": (480, 340)}
    titles = {"chassis": "chassis ESP32 (firmware/chassis_esp32)",
              "lift_imu": "lift/IMU ESP32 (firmware/lift_imu_esp32)"}  # fmt: skip
    for board, overlay, tx, rx, gnd in PI_LINKS:
        s = board_defaults(board)
        bx, by = boxes[board]
        rows = [("UART2 RX <- Pi TX", "%d" % s["uart_rx"]), ("UART2 TX -> Pi RX", "%d" % s["uart_tx"]),
                ("GND", "GND")] + _board_rows(board, s)  # fmt: skip
        bh = 36 + 22 * len(rows)
        c = colours[board]
        out.append('<rect x="%d" y="%d" width="500" height="%d" rx="8" fill="#f6f8fc" '
                   'stroke="%s" stroke-width="2"/>' % (bx, by, bh, c))  # fmt: skip
        out.append('<text x="%d" y="%d" font-weight="bold" fill="%s">%s</text>'
                   % (bx + 12, by + 22, c, _esc(titles[board])))  # fmt: skip
        ends = []
        for k, (label, gpio) in enumerate(rows):
            ry = by + 46 + 22 * k
            out.append('<text x="%d" y="%d">%s</text>' % (bx + 122, ry, _esc(label)))
            out.append('<text x="%d" y="%d" text-anchor="end" font-weight="bold">%s</text>'
                       % (bx + 112, ry, "GPIO " + gpio if gpio != "GND" else "GND"))  # fmt: skip
            ends.append((bx, ry - 4))
        # Lines: Pi TX -> board RX, board TX -> Pi RX, GND; each leaves its pin between two rows
        # of the header, so it crosses no other pin.
        for k, pin, text in ((0, GPIO_PIN[tx], "GPIO%d TXD%s" % (tx, overlay[-1])),
                             (1, GPIO_PIN[rx], "GPIO%d RXD%s" % (rx, overlay[-1])),
                             (2, gnd, "GND")):  # fmt: skip
            px, py = pos[pin]
            ex, ey = ends[k]
            lane = py - pitch // 2
            mid = 290 + 16 * k + (0 if board == "chassis" else 70)
            out.append('<polyline points="%d,%d %d,%d %d,%d %d,%d %d,%d" fill="none" stroke="%s" '
                       'stroke-width="2"/>' % (px, py, px + 13, lane, mid, lane, mid, ey, ex, ey,
                                               c if k < 2 else "#333"))  # fmt: skip
            legend.append((c, "header pin %d (%s) -> %s %s" % (pin, text, board, rows[k][0])))
    for k, (c, text) in enumerate(legend):
        out.append('<text x="20" y="%d" fill="%s">%s</text>' % (620 + 18 * k, c, _esc(text)))
    out.append('<text x="20" y="%d" font-size="11">Both sides are 3.3 V logic: wire TX to RX '
               'directly, never 5 V. A common ground per board. Keep the wires short (460800 bit/s).'
               '</text>' % (h - 36))  # fmt: skip
    out.append('<text x="20" y="%d" font-size="11">/boot/firmware/config.txt: dtoverlay=uart3 and '
               'dtoverlay=uart4. Names: /dev/holonomic-chassis, /dev/holonomic-lift (the udev rule '
               'of make install-service).</text>' % (h - 18))  # fmt: skip
    out.append("</svg>")
    return "\n".join(out) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m tools.wiring",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--out", default=OUT, help="SVG file to write (default: %(default)s)")
    args = ap.parse_args(argv)
    with open(args.out, "w") as f:
        f.write(svg())
    print("wiring: wrote %s" % args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
