"""The field model: marker dictionary, table markers, robots (host). Read from a TOML file.

Layouts change by year, so the year is a file, not code: vision_server/fields/*.toml.
"""

import math
import os
import tomllib

import cv2

FIELDS_DIR = os.path.join(os.path.dirname(__file__), "fields")


class FieldError(ValueError):
    """A field file that cannot be used; the message names the file and the entry."""


class TableMarker:
    def __init__(self, mid, x, y, size, yaw_deg=0.0):
        self.id, self.x, self.y, self.size = int(mid), float(x), float(y), float(size)
        self.yaw = math.radians(yaw_deg)


class Robot:
    """A tracked marker: id, height of the marker above the table (mm), marker size (mm), offset of
    the robot centre from the marker centre in the marker's frame (mm), ours or an opponent."""

    def __init__(self, mid, height, size, offset=(0.0, 0.0), name="", ours=True):
        self.id, self.height, self.size = int(mid), float(height), float(size)
        self.offset = (float(offset[0]), float(offset[1]))
        self.name = name or "robot %d" % mid
        self.ours = ours


class Field:
    def __init__(
        self, dictionary, markers, robots, default_robot_size, default_height, size_mm, name=""
    ):
        self.dictionary_name = dictionary
        self.markers = {m.id: m for m in markers}
        self.robots = {r.id: r for r in robots}
        self.default_robot_size = default_robot_size
        self.default_height = default_height
        self.size_mm = size_mm
        self.name = name
        try:
            self.dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
        except (AttributeError, TypeError):
            names = ", ".join(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
            raise FieldError(
                "unknown ArUco dictionary %r (OpenCV has %s)" % (dictionary, names)
            ) from None
        self.n_ids = int(self.dictionary.bytesList.shape[0])
        for kind, ids in (("table marker", self.markers), ("robot", self.robots)):
            for mid in ids:
                if not 0 <= mid < self.n_ids:
                    raise FieldError(
                        "%s id %d is outside %s (ids 0-%d): use a marker of that dictionary, or "
                        "name the dictionary of your markers (--dictionary, or 'dictionary' in the "
                        "field file)" % (kind, mid, dictionary, self.n_ids - 1)
                    )

    def unknown(self, ids):
        """The ids among ids that are neither table markers nor configured robots, sorted."""
        return sorted({int(i) for i in ids} - set(self.markers) - set(self.robots))

    def robot(self, mid):
        """The Robot of a marker id: configured, or an opponent with the default size and height."""
        r = self.robots.get(mid)
        if r is None and mid not in self.markers:
            r = Robot(
                mid, self.default_height, self.default_robot_size, ours=False, name="other %d" % mid
            )
        return r

    @classmethod
    def load(cls, path_or_name, robots=None, dictionary=None):
        """A field file by path, or by name from vision_server/fields ('eurobot2025').

        robots: a list of Robot that replaces the file's robots (None keeps them); dictionary: an
        ArUco dictionary name that replaces the file's (None keeps it)."""
        path = path_or_name
        if not os.path.exists(path):
            cand = os.path.join(FIELDS_DIR, path_or_name + ".toml")
            if os.path.exists(cand):
                path = cand
            else:
                names = sorted(f[:-5] for f in os.listdir(FIELDS_DIR) if f.endswith(".toml"))
                raise FieldError(
                    "field %s not found (shipped: %s)" % (path_or_name, ", ".join(names))
                )
        try:
            with open(path, "rb") as f:
                d = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise FieldError("field file %s is not valid TOML: %s" % (path, e)) from None
        try:
            markers = [
                TableMarker(
                    m["id"],
                    m["x"],
                    m["y"],
                    m.get("size", d["table_marker_size"]),
                    m.get("yaw_deg", 0.0),
                )
                for m in d["table_markers"]
            ]
            rs = [
                Robot(
                    r["id"],
                    r["height"],
                    r.get("size", d["robot_marker_size"]),
                    (r.get("offset_x", 0.0), r.get("offset_y", 0.0)),
                    r.get("name", ""),
                    r.get("ours", True),
                )
                for r in d.get("robots", [])
            ]
            if robots is not None:
                rs = list(robots)  # given on the command line: they replace the file's
            return cls(
                dictionary or d["dictionary"],
                markers,
                rs,
                float(d["robot_marker_size"]),
                float(d.get("default_robot_height", 430.0)),
                (float(d.get("table_x", 3000.0)), float(d.get("table_y", 2000.0))),
                d.get("name", path),
            )
        except KeyError as e:
            raise FieldError("field file %s lacks %s" % (path, e)) from None
