"""State layout of the default filter, named once (host, numpy).

The filter estimates the IMU's own point (where the accelerometer is), so the measured acceleration
integrates without lever-arm terms; the robot centre is derived: centre = p - R(theta) r_imu.
"""

PX = 0  # mm, IMU point, table frame
PY = 1  # mm
TH = 2  # rad, robot yaw in the table frame (counter-clockwise from +x)
VX = 3  # mm/s, IMU point velocity, table frame
VY = 4  # mm/s
OM = 5  # rad/s, yaw rate
BX = 6  # mm/s^2, accelerometer bias, IMU frame x
BY = 7  # mm/s^2, accelerometer bias, IMU frame y
PSI = 8  # rad, table yaw minus IMU yaw (the game rotation vector starts anywhere and drifts)
DLY = 9  # s, the camera's delay not in the datagram's age (learned online)
N = 10

POS = slice(PX, PY + 1)
VEL = slice(VX, VY + 1)
BIAS = slice(BX, BY + 1)
NAMES = ("px", "py", "theta", "vx", "vy", "omega", "bias_ax", "bias_ay", "yaw_offset", "cam_delay")
