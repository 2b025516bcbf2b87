#!/usr/bin/python3
"""Writes the SO(3) reference fixtures of tests/so3 with SciPy's Rotation.

The C++ tests (tests/so3/scipy_fixture_test.cc) compare src/so3 against these
files, so that the conversions are checked against an independent
implementation without running Python at test time.

Usage: /usr/bin/python3 tools/make_so3_fixtures.py [--out tests/fixtures/so3]

Files (CSV, one header row, every number printed with %.17g so that doubles
round-trip exactly; angles in radians; quaternions as w, x, y, z with w >= 0,
and when w == 0 the first non-zero of x, y, z positive; matrices row-major):
  conversions.csv  rotvec (Rotation.as_rotvec), quaternion, matrix of one
                   rotation; random ones plus angles near 0 and near pi.
  viewpoints.csv   PASCAL3D+ view (a, e, t), R = Rz(t) Rx(e - pi/2) Rz(-a) built
                   with Rotation.from_euler('ZXZ', [t, e - pi/2, -a]), the view
                   recovered from R by Rotation.as_euler (mapped to the ranges
                   azimuth [0, 2 pi), elevation [-pi/2, pi/2], theta (-pi, pi];
                   NaN where elevation is +-90 degrees: gimbal lock), and the
                   rotation of the flipped view (-a, e, -t).
  distances.csv    pairs of rotations (quaternions and matrices) and their
                   geodesic distance |(R1^-1 R2).magnitude()|; random pairs plus
                   distances near 0 and near pi.
  projections.csv  a 3D point, a view and a PASCAL3D+ camera, and the pixel
                   computed step by step as docs/pascal3d_conventions.md states.
  head_outputs.csv 6D head outputs (a1, a2) with their Gram-Schmidt rotation
                   (scipy.linalg.qr), and 3x3 matrices M with the nearest
                   rotation (scipy.linalg.svd), row-major.
"""

import argparse
import math
import os
import warnings

import numpy as np
from scipy.spatial.transform import Rotation

NEAR_ZERO_ANGLES = [0.0, 1e-15, 1e-13, 1e-12, 1e-10, 1e-9, 1e-8, 1e-7, 1e-6,
                    1e-5, 1e-3]
NEAR_PI_ANGLES = [math.pi - d for d in
                  [0.0, 1e-15, 1e-13, 1e-12, 1e-10, 1e-9, 1e-7, 1e-5, 1e-3]]


def canonical_wxyz(r):
    """Quaternion (w, x, y, z) of a single Rotation with the canonical sign."""
    x, y, z, w = r.as_quat()
    q = np.array([w, x, y, z])
    for c in q:
        if c > 0:
            return q
        if c < 0:
            return -q
    return q


def random_axis(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def special_axes(rng):
    """Coordinate axes and axes with zero components (pivot edge cases)."""
    axes = [np.array(a, dtype=float) for a in
            [(1, 0, 0), (0, 1, 0), (0, 0, 1), (-1, 0, 0), (0, 0, -1),
             (1, 1, 0), (0, 1, -1), (1, 0, 1), (1, 1, 1), (-1, 2, -3)]]
    return [a / np.linalg.norm(a) for a in axes] + [random_axis(rng)
                                                    for _ in range(3)]


def fmt(values):
    return ",".join("%.17g" % v for v in values)


def write_csv(path, header, rows):
    with open(path, "w") as f:
        f.write(",".join(header) + "\n")
        for row in rows:
            f.write(fmt(row) + "\n")
    print("wrote %s (%d rows)" % (path, len(rows)))


def rz(p):
    c, s = math.cos(p), math.sin(p)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rx(p):
    c, s = math.cos(p), math.sin(p)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def view_rotation(a, e, t):
    """R = Rz(t) Rx(e - pi/2) Rz(-a) through SciPy (intrinsic Z-X-Z)."""
    r = Rotation.from_euler("ZXZ", [t, e - math.pi / 2, -a])
    m = r.as_matrix()
    # The axis order and signs of from_euler are easy to get wrong: check the
    # SciPy matrix against the product of the elementary rotations.
    assert np.abs(m - rz(t) @ rx(e - math.pi / 2) @ rz(-a)).max() < 1e-14
    return m


def wrap(x, lo):
    """x mod 2 pi in [lo, lo + 2 pi)."""
    return lo + math.fmod(math.fmod(x - lo, 2 * math.pi) + 2 * math.pi,
                          2 * math.pi)


def view_from_scipy(m):
    """(a, e, t) of R through Rotation.as_euler; NaNs at gimbal lock.

    SciPy's proper Euler angles (alpha, beta, gamma) have beta in [0, pi],
    while here beta = e - pi/2 lies in [-pi, 0]. Since
    Rz(alpha) Rx(beta) Rz(gamma) = Rz(alpha + pi) Rx(-beta) Rz(gamma + pi):
    t = alpha + pi, e = pi/2 - beta, a = -(gamma + pi).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        alpha, beta, gamma = Rotation.from_matrix(m).as_euler("ZXZ")
    e = math.pi / 2 - beta
    if abs(math.cos(e)) < 1e-7:
        return [math.nan] * 3
    a = wrap(-(gamma + math.pi), 0.0)
    t = -wrap(-(alpha + math.pi), -math.pi)  # in (-pi, pi]
    return [a, e, t]


def conversions(rng):
    rows = []
    rotations = list(Rotation.random(160, random_state=rng.integers(1 << 31)))
    for angle in NEAR_ZERO_ANGLES + NEAR_PI_ANGLES:
        for axis in special_axes(rng)[:8]:
            rotations.append(Rotation.from_rotvec(angle * axis))
    for angle in [math.pi + 1e-13, math.pi + 1e-9, 1.5 * math.pi, 3.0]:
        rotations.append(Rotation.from_rotvec(angle * random_axis(rng)))
    for r in rotations:
        rows.append(list(r.as_rotvec()) + list(canonical_wxyz(r)) +
                    list(r.as_matrix().reshape(-1)))
    header = ["rx", "ry", "rz", "qw", "qx", "qy", "qz"] + [
        "m%d%d" % (i, j) for i in range(3) for j in range(3)]
    return header, rows


def viewpoints(rng):
    views = []
    for _ in range(150):
        views.append([rng.uniform(0, 2 * math.pi),
                      rng.uniform(-math.pi / 2, math.pi / 2),
                      rng.uniform(-math.pi, math.pi)])
    # PASCAL3D+-like whole degrees.
    for _ in range(30):
        views.append([math.radians(rng.integers(0, 360)),
                      math.radians(rng.integers(-90, 91)),
                      math.radians(rng.integers(-180, 181))])
    # Degenerate and near-degenerate elevations, and range edges.
    for e in [math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-12,
              -math.pi / 2 + 1e-12, math.pi / 2 - 1e-8, -math.pi / 2 + 1e-8]:
        for _ in range(4):
            views.append([rng.uniform(0, 2 * math.pi), e,
                          rng.uniform(-math.pi, math.pi)])
        views.append([0.0, e, 0.3])
    for a in [0.0, 1e-13, 2 * math.pi - 1e-13, math.pi]:
        for t in [math.pi, -math.pi + 1e-13, 0.0, math.pi - 1e-13]:
            views.append([a, rng.uniform(-1.4, 1.4), t])
    rows = []
    for a, e, t in views:
        m = view_rotation(a, e, t)
        flipped = view_rotation(-a, e, -t)
        rows.append([a, e, t] + list(m.reshape(-1)) + view_from_scipy(m) +
                    list(flipped.reshape(-1)))
    header = (["azimuth", "elevation", "theta"] +
              ["m%d%d" % (i, j) for i in range(3) for j in range(3)] +
              ["scipy_azimuth", "scipy_elevation", "scipy_theta"] +
              ["f%d%d" % (i, j) for i in range(3) for j in range(3)])
    return header, rows


def distances(rng):
    pairs = []
    for _ in range(100):
        r1, r2 = Rotation.random(2, random_state=rng.integers(1 << 31))
        pairs.append((r1, r2))
    for angle in NEAR_ZERO_ANGLES + NEAR_PI_ANGLES:
        for _ in range(3):
            r1 = Rotation.random(random_state=rng.integers(1 << 31))
            pairs.append((r1, r1 * Rotation.from_rotvec(angle *
                                                        random_axis(rng))))
    # Near pi about coordinate axes from the identity (zero pivots).
    for angle in [math.pi, math.pi - 1e-12]:
        for axis in special_axes(rng)[:6]:
            pairs.append((Rotation.identity(),
                          Rotation.from_rotvec(angle * axis)))
    rows = []
    for k, (r1, r2) in enumerate(pairs):
        q1, q2 = canonical_wxyz(r1), canonical_wxyz(r2)
        if k % 3 == 1:
            q2 = -q2  # d_Q must not care about the sign
        if k % 5 == 2:
            q1 = 2.5 * q1  # nor about the norm
        d = (r1.inv() * r2).magnitude()
        rows.append(list(q1) + list(q2) + list(r1.as_matrix().reshape(-1)) +
                    list(r2.as_matrix().reshape(-1)) + [d])
    header = (["q1w", "q1x", "q1y", "q1z", "q2w", "q2x", "q2y", "q2z"] +
              ["a%d%d" % (i, j) for i in range(3) for j in range(3)] +
              ["b%d%d" % (i, j) for i in range(3) for j in range(3)] +
              ["distance"])
    return header, rows


def project_literal(x, a, e, t, d, f, viewport, px, py):
    """docs/pascal3d_conventions.md, step by step."""
    c = d * np.array([math.cos(e) * math.sin(a), -math.cos(e) * math.cos(a),
                      math.sin(e)])
    xc = rx(e - math.pi / 2) @ rz(-a) @ (x - c)
    u0 = viewport * f * xc[0] / -xc[2]
    v0 = viewport * f * xc[1] / -xc[2]
    u1 = math.cos(t) * u0 - math.sin(t) * v0
    v1 = math.sin(t) * u0 + math.cos(t) * v0
    return u1 + px, -v1 + py


def projections(rng):
    rows = []
    for k in range(120):
        a = rng.uniform(0, 2 * math.pi)
        e = rng.uniform(-math.pi / 2, math.pi / 2)
        t = rng.uniform(-math.pi, math.pi)
        d = rng.uniform(2.0, 30.0)
        f = 1.0 if k % 4 else rng.uniform(0.5, 2.0)
        viewport = 3000.0 if k % 5 else 2000.0
        px, py = rng.uniform(0, 600), rng.uniform(0, 500)
        x = rng.uniform(-1, 1, size=3) * (0.0 if k % 10 == 0 else 1.0)
        u, v = project_literal(x, a, e, t, d, f, viewport, px, py)
        rows.append([a, e, t, d, f, viewport, px, py] + list(x) + [u, v])
    header = ["azimuth", "elevation", "theta", "distance", "focal", "viewport",
              "px", "py", "x", "y", "z", "u", "v"]
    return header, rows


def head_outputs(rng):
    """6D and 9D head outputs and their rotations by SciPy's linear algebra.

    6D (Zhou et al. 2019): R's columns are the Q of the QR decomposition of
    the 3x2 matrix [a1 a2] with the signs that make R's diagonal positive
    (that is Gram-Schmidt), completed by b1 x b2. 9D (Levinson et al. 2020):
    U diag(1, 1, det(U V^T)) V^T from scipy.linalg.svd of M. Random
    Gaussian outputs, scaled ones, and near-degenerate 6D pairs (a2 almost
    parallel to a1) and 9D matrices (rank 2, negative determinant).
    """
    from scipy import linalg
    rows = []
    for k in range(200):
        a = rng.normal(size=6) * (10.0 ** rng.uniform(-2, 2))
        if k % 10 == 9:
            a[3:] = a[:3] * 1.7 + 1e-3 * rng.normal(size=3)
        q, r = linalg.qr(np.stack([a[:3], a[3:]], axis=1), mode="economic")
        q = q * np.sign(np.diag(r))
        b = np.column_stack([q[:, 0], q[:, 1], np.cross(q[:, 0], q[:, 1])])
        m = rng.normal(size=(3, 3)) * (10.0 ** rng.uniform(-2, 2))
        if k % 10 == 8:
            m[2] = m[0] + m[1]  # rank 2
        if k % 10 == 7:
            m[0] = -m[0] if linalg.det(m) > 0 else m[0]  # det < 0
        u, _, vt = linalg.svd(m)
        d = np.diag([1.0, 1.0, np.sign(linalg.det(u @ vt))])
        p = u @ d @ vt
        rows.append(list(a) + list(b.reshape(-1)) + list(m.reshape(-1)) +
                    list(p.reshape(-1)))
    header = (["a%d" % i for i in range(6)] +
              ["r6_%d%d" % (i, j) for i in range(3) for j in range(3)] +
              ["m%d%d" % (i, j) for i in range(3) for j in range(3)] +
              ["r9_%d%d" % (i, j) for i in range(3) for j in range(3)])
    return header, rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = os.path.dirname(os.path.abspath(__file__))
    parser.add_argument("--out", default=os.path.join(here, "..", "tests",
                                                      "fixtures", "so3"))
    parser.add_argument("--seed", type=int, default=20170602)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    for name, make in [("conversions", conversions), ("viewpoints", viewpoints),
                       ("distances", distances), ("projections", projections),
                       ("head_outputs", head_outputs)]:
        header, rows = make(rng)
        write_csv(os.path.join(args.out, name + ".csv"), header, rows)


if __name__ == "__main__":
    main()
