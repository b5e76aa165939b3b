"""Lift/IMU board settings: pins, IMU rates, lift geometry and control, servos (MicroPython).

Override any of them in lift_config.json on the board (make flash BOARD=lift_imu CONFIG=file.json).
"""

from portable.settings import SAFETY_INPUTS

# ESP32 DevKit pins; 34/35 are input-only, fine for encoder channels.
# fmt: off
TABLE = (
    ("uart_id", 2, 1, 2, "", "UART to the Pi; UART0 stays the REPL"),
    ("uart_tx", 17, 0, 39, "GPIO", "TX to the Pi's RX"),
    ("uart_rx", 16, 0, 39, "GPIO", "RX from the Pi's TX"),
    ("baud", 460800, 9600, 2000000, "bit/s", "UART speed; 400 Hz of IMU frames need >= 230400"),
    ("i2c_id", 0, 0, 1, "", "I2C controller for the BNO086"),
    ("i2c_sda", 21, 0, 39, "GPIO", "I2C data"),
    ("i2c_scl", 22, 0, 39, "GPIO", "I2C clock"),
    ("i2c_hz", 400000, 100000, 400000, "Hz", "I2C clock; the BNO086 allows 400 kHz"),
    ("imu_addr", 0x4A, 0x4A, 0x4B, "", "0x4A, or 0x4B on SparkFun boards with the jumper open"),
    ("imu_int", 4, 0, 39, "GPIO", "BNO086 INT (active low)"),
    ("imu_rst", 5, 0, 39, "GPIO", "BNO086 RST (active low)"),
    ("imu_interval_us", 5000, 2500, 100000, "us", "report interval: 5000 = 200 Hz, 2500 = 400 Hz"),
    ("imu_rotation", "game", None, None, "", "'game' (0x08, no magnetometer) or 'rotation' (0x05)"),
    ("imu_stall_ms", 100, 20, 2000, "ms", "no report for this long: hard reset and re-enable"),
    ("queue_len", 64, 4, 512, "samples", "IMU samples waiting for the UART; beyond, dropped and counted"),
    ("lift_pwm", 25, 0, 39, "GPIO", "DRV8801 PWM, both lift drivers"),
    ("lift_dir", 26, 0, 39, "GPIO", "DRV8801 PHASE, shared; one motor is wired reversed"),
    ("lift_pwm_hz", 20000, 100, 100000, "Hz", "lift PWM frequency"),
    ("enc_pins", ((32, 33), (34, 35)), None, None, "GPIO", "(A, B) of the left and right lift encoders"),
    ("enc_invert", (0, 1), None, None, "0/1", "1 flips an encoder (the reversed motor)"),
    ("counts_per_mm", 51.0, 1.0, 10000.0, "counts/mm", "4x quadrature counts per mm of lift travel"),
    ("lift_max_mm", 250.0, 10.0, 2000.0, "mm", "upper soft limit"),
    ("lift_min_mm", 0.0, 0.0, 100.0, "mm", "lower soft limit (0 = the homed bottom)"),
    ("kp", 0.04, 0.001, 1.0, "duty/mm", "position gain"),
    ("max_duty", 0.8, 0.1, 1.0, "duty", "largest lift duty"),
    ("min_duty", 0.12, 0.0, 0.5, "duty", "smallest duty that moves the lift"),
    ("tolerance_mm", 1.0, 0.1, 20.0, "mm", "close enough to the target"),
    ("speed_max", 120.0, 1.0, 2000.0, "mm/s", "lift speed at max_duty (speed mode)"),
    ("home_duty", 0.3, 0.05, 1.0, "duty", "downward duty while homing"),
    ("stall_ms", 300, 50, 5000, "ms", "driven above stall_duty with no encoder progress: cut power"),
    ("stall_duty", 0.15, 0.0, 1.0, "duty", "duty above which no progress means a stall"),
    ("stall_counts", 3, 1, 1000, "counts", "progress smaller than this in stall_ms is none"),
    ("servo_pins", (18, 19), None, None, "GPIO", "left and right gripper servos (MG996)"),
    ("servo_min_us", 770, 400, 1500, "us", "pulse at 0 deg (MG996R measured ~770)"),
    ("servo_max_us", 2190, 1500, 2600, "us", "pulse at servo_range_deg (MG996R ~2190)"),
    ("servo_range_deg", 130.0, 10.0, 270.0, "deg", "travel between the two pulses"),
    ("servo_invert", (0, 1), None, None, "0/1", "1 mirrors a servo (the right one faces the left)"),
    ("servo_open_deg", 20.0, 0.0, 270.0, "deg", "open preset"),
    ("servo_close_deg", 100.0, 0.0, 270.0, "deg", "close preset"),
    ("link_timeout_ms", 300, 50, 5000, "ms", "no valid frame from the Pi for this long: silent"),
    ("on_silence", "hold", None, None, "", "'hold' (keep targets) or 'safe' (lift off, servos limp)"),
    ("poll_us", 200, 50, 5000, "us", "loop sleep: INT is answered within about this"),
    ("lift_hz", 100, 10, 1000, "Hz", "lift control rate"),
    ("status_hz", 10, 1, 100, "Hz", "lift_status and imu_status rate"),
    ("heartbeat_hz", 2, 1, 50, "Hz", "heartbeat rate"),
    ("wdt_ms", 2000, 1000, 60000, "ms", "hardware watchdog timeout"),
    ("maint_pin", 0, 0, 39, "GPIO", "held low at boot (BOOT button): no main loop, no watchdog"),
)
# fmt: on
TABLE += SAFETY_INPUTS  # estop_* and cord_*: optional e-stop button and start cord

CONFIG_FILE = "lift_config.json"


def overrides():
    """Overrides from CONFIG_FILE on the board, {} if there is none; ValueError if unreadable."""
    from portable.settings import read_overrides

    return read_overrides(CONFIG_FILE)


def pins_at_boot():
    """Pins boot.py drives low first (config file if usable, else the defaults)."""
    from portable.settings import boot_pins

    return boot_pins(TABLE, overrides, ("lift_pwm", "servo_pins"))
