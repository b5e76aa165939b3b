"""Is a camera pose physically possible, and if not, what is likely wrong: the field file, the
calibration or the dictionary (host).

A pose from the table markers that puts the camera under the table, behind the markers, or that
reprojects them far worse than the calibration does is not used: the robot poses it would give are
wrong by as much. Each refusal is one line that names the likely cause and the command that fixes it.
"""

import math

import cv2
import numpy as np

MIN_HEIGHT_MM = 100.0  # a camera centre lower than this above the table cannot see it from above
# Reprojection above this many times the calibration's RMS, and above the floor, is not a layout
# imperfection: the real 2023 frames against the rules' layout (markers placed by hand) reproject
# to 2-5 px, against their survey to under 1 px; a wrong year's layout gave 127 px.
REPROJ_FACTOR = 10.0
REPROJ_FLOOR_PX = 12.0
# The dictionaries probed when no table marker is seen: each family at its largest size (the
# smaller ones are its first ids), so an id tells the smallest dictionary that holds it.
FAMILIES = (
    ("DICT_4X4", (50, 100, 250, 1000)),
    ("DICT_5X5", (50, 100, 250, 1000)),
    ("DICT_6X6", (50, 100, 250, 1000)),
    ("DICT_7X7", (50, 100, 250, 1000)),
)
OTHERS = ("DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_36h11", "DICT_APRILTAG_25h9", "DICT_APRILTAG_16h5",
          "DICT_ARUCO_MIP_36h12")  # fmt: skip

SURVEY = "measure it with `python -m vision_server survey` and give that file as --field"
CALIBRATE = ("calibrate again at the resolution the camera streams, with focus and zoom locked "
             "(autofocus moves the focal length)")  # fmt: skip


def reprojection_limit_px(calib):
    """Largest plausible reprojection RMS (px) of a camera pose made with calib."""
    rms = calib.rms_px
    return max(REPROJ_FACTOR * rms, REPROJ_FLOOR_PX) if math.isfinite(rms) else REPROJ_FLOOR_PX


def camera_problem(cam, calib, field, seen):
    """One line naming why the camera pose cam (from the table markers seen, ids) cannot be right
    and what to do, or None if it is plausible. field: the field.Field the pose was fitted to."""
    z = float(cam.centre[2])
    name = field.name
    if z < MIN_HEIGHT_MM:
        where = "below the table" if z < 0 else "in the table's plane"
        return ("camera pose refused: it puts the camera %s (z = %.0f mm) with markers %s: the "
                "field file (%s) does not match this table: %s"
                % (where, z, _ids(seen), name, SURVEY))  # fmt: skip
    pts = np.array([[field.markers[i].x, field.markers[i].y, 0.0] for i in seen])
    in_cam = pts @ cam.R.T + cam.tvec
    if np.any(in_cam[:, 2] <= 0):
        return ("camera pose refused: it puts markers %s behind the camera: the field file (%s) "
                "does not match this table: %s" % (_ids(seen), name, SURVEY))  # fmt: skip
    limit = reprojection_limit_px(calib)
    if not cam.reproj_px <= limit:
        rms = "%.2f px" % calib.rms_px if math.isfinite(calib.rms_px) else "not recorded"
        return ("camera pose refused: the table markers %s reproject to %.1f px (calibration RMS "
                "%s, plausible up to %.0f px): either the field file (%s) does not match this "
                "table: %s; or the calibration is not this camera's as it streams now: %s"
                % (_ids(seen), cam.reproj_px, rms, limit, name, SURVEY, CALIBRATE))  # fmt: skip
    return None


def _ids(seen):
    return ", ".join(str(i) for i in sorted(seen))


def other_dictionary(gray, field, min_markers=2):
    """(dictionary name, ids) of another ArUco dictionary whose markers gray shows (at least
    min_markers of them, and more than the field's own dictionary finds), or None."""
    own = _find(gray, field.dictionary)
    best = None
    candidates = [(fam + "_1000", fam, sizes) for fam, sizes in FAMILIES]
    candidates += [(n, None, None) for n in OTHERS]
    for full, fam, sizes in candidates:
        d = getattr(cv2.aruco, full, None)
        if d is None:
            continue
        ids = _find(gray, cv2.aruco.getPredefinedDictionary(d))
        if len(ids) < min_markers or len(ids) <= len(own):
            continue
        name = full
        if sizes is not None:  # the smallest dictionary of the family that holds every id seen
            name = "%s_%d" % (fam, next(n for n in sizes if max(ids) < n))
        if name == field.dictionary_name:
            continue
        if best is None or len(ids) > len(best[1]):
            best = (name, ids)
    return best


def _find(gray, dictionary):
    """Sorted ids of the markers of dictionary that OpenCV's default detector finds in gray."""
    det = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
    _c, ids, _r = det.detectMarkers(gray)
    return [] if ids is None else sorted({int(i) for i in ids.ravel()})


def dictionary_problem(gray, field):
    """One line naming a wrong dictionary when gray shows no table markers of field's dictionary
    but markers of another one, or None."""
    other = other_dictionary(gray, field)
    if other is None:
        return None
    name, ids = other
    table = sorted(set(ids) & set(field.markers))
    return ("no table markers of %s seen, but %d markers of %s are (ids %s%s): the markers are of "
            "another dictionary: use --dictionary %s, or set dictionary = \"%s\" in the field file"
            % (field.dictionary_name, len(ids), name, ", ".join(map(str, ids[:12])),
               ", among them the table's %s" % ", ".join(map(str, table)) if table else "",
               name, name))  # fmt: skip
