#!/usr/bin/env python3
"""GPS residuals of a COLMAP sparse model: the camera centres are fitted to the GPS priors stored
in a COLMAP database (images.prior_tx/ty/tz = lat, lon, alt, as feature_extractor and mapbuilder
write them) by a least-squares similarity (Umeyama) in a local ENU frame (WGS84, origin at the
first image's fix), and the horizontal / vertical RMS is printed as "H / V" in metres.

  gps_residuals.py MODEL_DIR DATABASE [--heights]

--heights also prints, per image in name order, the camera height above the model's ground
(metres along the landmarks' plane normal above their median, at the fitted scale) next to the
GPS altitude relative to the first image: the two columns climb together where both are right.
Needs python3-numpy and the colmap CLI (model_converter)."""
import math
import os
import sqlite3
import subprocess
import sys
import tempfile

import numpy as np


def quat_to_r(w, x, y, z):
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def read_model(path):
    tmp = tempfile.mkdtemp()
    subprocess.run(["colmap", "model_converter", "--input_path", path, "--output_path", tmp,
                    "--output_type", "TXT"], check=True, capture_output=True,
                   env=dict(os.environ, QT_QPA_PLATFORM="offscreen"))
    centres = {}
    lines = [l for l in open(os.path.join(tmp, "images.txt")) if not l.startswith("#")]
    for i in range(0, len(lines) - 1, 2):
        p = lines[i].split()
        r = quat_to_r(*map(float, p[1:5]))
        centres[p[9]] = -r.T @ np.array(list(map(float, p[5:8])))
    points = np.array([list(map(float, l.split()[1:4])) for l in open(os.path.join(tmp, "points3D.txt"))
                       if not l.startswith("#")])
    return centres, points


def ecef(lat, lon, h):
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    la, lo = math.radians(lat), math.radians(lon)
    n = a / math.sqrt(1 - e2 * math.sin(la) ** 2)
    return np.array([(n + h) * math.cos(la) * math.cos(lo), (n + h) * math.cos(la) * math.sin(lo),
                     (n * (1 - e2) + h) * math.sin(la)])


def umeyama(x, y):
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    u, d, vt = np.linalg.svd(yc.T @ xc / len(x))
    e = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        e[2, 2] = -1
    r = u @ e @ vt
    s = np.trace(np.diag(d) @ e) / ((xc ** 2).sum() / len(x))
    return s, r, my - s * r @ mx


def main():
    centres, points = read_model(sys.argv[1])
    db = sqlite3.connect(sys.argv[2])
    gps = {n: (a, b, c) for n, a, b, c in
           db.execute("select name, prior_tx, prior_ty, prior_tz from images")
           if a is not None and not (a == 0 and b == 0)}
    names = sorted(n for n in centres if n in gps)
    lat0, lon0, h0 = gps[names[0]]
    la, lo = math.radians(lat0), math.radians(lon0)
    enu_from_ecef = np.array([[-math.sin(lo), math.cos(lo), 0],
                              [-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)],
                              [math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)]])
    o = ecef(lat0, lon0, h0)
    g = np.array([enu_from_ecef @ (ecef(*gps[n]) - o) for n in names])
    c = np.array([centres[n] for n in names])
    s, r, t = umeyama(c, g)
    res = (s * (r @ c.T)).T + t - g
    print("%.1f / %.1f" % (math.sqrt((res[:, :2] ** 2).sum(1).mean()), math.sqrt((res[:, 2] ** 2).mean())))
    if "--heights" in sys.argv:
        # Level by the ground itself (plane normal of the landmarks, towards the cameras), not by the
        # GPS fit, which tilts the model when the GPS altitude drifts.
        centred = points - points.mean(0)
        normal = np.linalg.eigh(centred.T @ centred)[1][:, 0]
        if (c.mean(0) - points.mean(0)) @ normal < 0:
            normal = -normal
        ground = np.median(points @ normal)
        h = s * (c @ normal - ground)
        for k, n in enumerate(names):
            print("%s model_height_m %6.1f gps_alt_minus_first_m %6.1f" % (n, h[k], g[k, 2]))

if __name__ == "__main__":
    main()
