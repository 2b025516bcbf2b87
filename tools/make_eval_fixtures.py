#!/usr/bin/python3
"""Writes the fixtures of tests/eval/ (tests/fixtures/eval/) from an independent SciPy computation.

Run with /usr/bin/python3 (numpy + scipy):
    /usr/bin/python3 tools/make_eval_fixtures.py [--out tests/fixtures/eval] [--seed 6]

Outputs (in --out):
  gt.csv             ground truth, viewpoint form: sample_id,class,azimuth,elevation,theta (deg)
  pred_angles.csv    run "angles": predicted viewpoints, rows shuffled
  pred_matrix.csv    run "matrix": predicted rotations r11..r33 (row-major), rows shuffled
  expected_errors.csv   sample_id,class,error_angles_deg,error_matrix_deg (gt order)
  expected_metrics.json per run: per-category count, MedErr, Acc@pi/6, and the means

Conventions (../shared/docs/pascal3d_conventions.md): R = Rz(t) Rx(e - pi/2) Rz(-a),
error = |Log(R_gt^T R_pred)| = ||log(R_gt^T R_pred)||_F / sqrt(2) in degrees,
MedErr = numpy.median (mean of the two middle values for even counts),
Acc@pi/6 = fraction of errors <= 30 degrees, Acc@pi/18 <= 10 degrees. Nothing here uses the C++ code.
"""

import argparse
import csv
import json
import os

import numpy as np
from scipy.spatial.transform import Rotation

CLASSES = ["aeroplane", "bicycle", "boat", "bottle", "bus", "car", "chair",
           "diningtable", "motorbike", "sofa", "train", "tvmonitor"]
# Mixed odd and even counts so both median branches are exercised.
COUNTS = [7, 8, 5, 6, 9, 10, 4, 3, 6, 5, 7, 8]
# Per-sample noise scales (degrees): some well inside 30, some around it, some far.
NOISE_SCALES = [1.0, 8.0, 25.0, 60.0, 150.0]


def viewpoint_rotation(azimuth, elevation, theta):
    """R = Rz(t) Rx(e - 90) Rz(-a), all in degrees, via SciPy intrinsic Euler angles."""
    return Rotation.from_euler("ZXZ", [theta, elevation - 90.0, -azimuth], degrees=True)


def explicit_rotation(azimuth, elevation, theta):
    """The same matrix written out from the elementary rotations, as a cross-check."""
    def rz(p):
        c, s = np.cos(p), np.sin(p)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])

    def rx(p):
        c, s = np.cos(p), np.sin(p)
        return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])

    a, e, t = np.radians([azimuth, elevation, theta])
    return rz(t) @ rx(e - np.pi / 2) @ rz(-a)


def geodesic_deg(r_gt, r_pred):
    return float(np.degrees((r_gt.inv() * r_pred).magnitude()))


def metrics(errors_by_class):
    per_class = {}
    for cls in CLASSES:
        errs = np.array(errors_by_class[cls])
        per_class[cls] = {
            "count": int(errs.size),
            "med_err_deg": float(np.median(errs)),
            "acc_pi6": float(np.mean(errs <= 30.0)),
            "acc_pi18": float(np.mean(errs <= 10.0)),
        }
    return {
        "per_category": per_class,
        "mean_med_err_deg": float(np.mean([per_class[c]["med_err_deg"] for c in CLASSES])),
        "mean_acc_pi6": float(np.mean([per_class[c]["acc_pi6"] for c in CLASSES])),
        "mean_acc_pi18": float(np.mean([per_class[c]["acc_pi18"] for c in CLASSES])),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "..", "tests", "fixtures", "eval"))
    parser.add_argument("--seed", type=int, default=6)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    os.makedirs(args.out, exist_ok=True)

    # Ground truth: values rounded to 6 decimals, and every number below is computed
    # from the rounded value, exactly what the C++ reader parses.
    gt = []
    for cls, count in zip(CLASSES, COUNTS):
        for k in range(count):
            sample_id = "%s_%03d" % (cls[:4], k)
            a = round(float(rng.uniform(0, 360)), 6)
            e = round(float(rng.uniform(-85, 85)), 6)
            t = round(float(rng.uniform(-180, 180)), 6)
            gt.append((sample_id, cls, a, e, t))

    pred_angles, pred_matrix, rows = [], [], []
    errors_angles = {c: [] for c in CLASSES}
    errors_matrix = {c: [] for c in CLASSES}
    for sample_id, cls, a, e, t in gt:
        r_gt = viewpoint_rotation(a, e, t)
        assert np.allclose(r_gt.as_matrix(), explicit_rotation(a, e, t), atol=1e-12)

        # Run "angles": perturb the three angles (elevation may leave [-90, 90]; the
        # formula still defines a rotation).
        scale = NOISE_SCALES[rng.integers(len(NOISE_SCALES))]
        pa = round(float(a + rng.normal(0, scale)) % 360.0, 6)
        pe = round(float(e + rng.normal(0, scale / 3)), 6)
        pt = round(float(t + rng.normal(0, scale / 3)), 6)
        err_a = geodesic_deg(r_gt, viewpoint_rotation(pa, pe, pt))
        pred_angles.append((sample_id, cls, pa, pe, pt))

        # Run "matrix": R_gt Exp(w) with |w| drawn per scale, including near 180.
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = min(abs(float(rng.normal(0, NOISE_SCALES[rng.integers(len(NOISE_SCALES))]))),
                    179.9)
        r_pred = r_gt * Rotation.from_rotvec(np.radians(angle) * axis)
        m = r_pred.as_matrix()
        # Re-read the matrix from its printed form so the reference uses those digits.
        printed = ["%.17g" % v for v in m.reshape(-1)]
        m_read = np.array([float(v) for v in printed]).reshape(3, 3)
        err_m = geodesic_deg(r_gt, Rotation.from_matrix(m_read))
        pred_matrix.append([sample_id, cls] + printed)

        errors_angles[cls].append(err_a)
        errors_matrix[cls].append(err_m)
        rows.append((sample_id, cls, err_a, err_m))

    order_a = rng.permutation(len(pred_angles))
    order_m = rng.permutation(len(pred_matrix))

    with open(os.path.join(args.out, "gt.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["sample_id", "class", "azimuth", "elevation", "theta"])
        for sample_id, cls, a, e, t in gt:
            w.writerow([sample_id, cls, "%.6f" % a, "%.6f" % e, "%.6f" % t])
    with open(os.path.join(args.out, "pred_angles.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["sample_id", "class", "azimuth", "elevation", "theta"])
        for i in order_a:
            sample_id, cls, a, e, t = pred_angles[i]
            w.writerow([sample_id, cls, "%.6f" % a, "%.6f" % e, "%.6f" % t])
    with open(os.path.join(args.out, "pred_matrix.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["sample_id", "class"] + ["r%d%d" % (i, j) for i in (1, 2, 3)
                                             for j in (1, 2, 3)])
        for i in order_m:
            w.writerow(pred_matrix[i])
    with open(os.path.join(args.out, "expected_errors.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["sample_id", "class", "error_angles_deg", "error_matrix_deg"])
        for sample_id, cls, err_a, err_m in rows:
            w.writerow([sample_id, cls, "%.12f" % err_a, "%.12f" % err_m])
    expected = {
        "generator": "tools/make_eval_fixtures.py --seed %d (numpy %s, scipy Rotation)"
                     % (args.seed, np.__version__),
        "runs": {"angles": metrics(errors_angles), "matrix": metrics(errors_matrix)},
    }
    with open(os.path.join(args.out, "expected_metrics.json"), "w") as f:
        json.dump(expected, f, indent=2)
        f.write("\n")
    n_near = sum(1 for r in rows for x in r[2:]
                 if min(abs(x - 30.0), abs(x - 10.0)) < 1e-6)
    assert n_near == 0, "a sample lies within 1e-6 deg of a threshold"
    print("wrote %d samples to %s" % (len(gt), os.path.abspath(args.out)))


if __name__ == "__main__":
    main()
