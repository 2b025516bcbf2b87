#!/usr/bin/python3
"""Joint detection and viewpoint metrics, computed independently of the C++.

Written from ../shared/docs/pascal3d_conventions.md ("Detection metrics",
"Camera and rotation") and docs/eval.md (detected-box MedErr), not from
src/eval/detection_metrics.cc, so that tests/apps/detection_reference_cli_test.cc
can check `posereg eval --detections` against it:

  matching   per class and image, detections in file order; a detection is a
             true positive when its best-IoU non-difficult object (IoU with +1
             widths, the first on ties) has IoU >= 0.5 and is not yet matched;
  curves     detections sorted by score (stable), prec = TP / i,
             acc = TP-with-correct-view / i, rec = TP / N_gt;
  VOCap      all-point interpolated area (VOC2010+);
  AVP_N      correct view: the azimuth bins of N agree (bin k centred at
             k * 360 / N);
  ARP_pi/6   correct view: geodesic error < 30 degrees (1e-9 tolerance);
  MedErr     every non-difficult object with a viewpoint takes the detection
             of its class in its image with the largest IoU (> 0; ties: higher
             score, then earlier in the file); median of the geodesic errors;
             objects no detection overlaps are counted as "no detection".
Objects without a viewpoint count in N_gt and are never a correct view.

Rotation R = Rz(theta) Rx(elevation - pi/2) Rz(-azimuth); geodesic error
|Log(R1^T R2)| by atan2(|vee(M - M^T)| / 2, (tr M - 1) / 2), M = R1^T R2.

Usage:
  detection_metrics_reference.py --ground_truth=GT.csv --detections=D.csv
GT.csv: image_id,class,x1,y1,x2,y2,difficult,has_viewpoint,azimuth,elevation,
theta (0/1 flags, degrees). D.csv: posed detections (image,class,score,x1,y1,
x2,y2,azimuth,elevation,theta; other columns ignored). Prints JSON
{"per_category": {class: {...} | null}, "mean": {...}} with NaN as null.
"""

import argparse
import csv
import json
import math
import os
import sys

import numpy as np

CLASSES = ["aeroplane", "bicycle", "boat", "bottle", "bus", "car", "chair",
           "diningtable", "motorbike", "sofa", "train", "tvmonitor"]
BINS = [4, 8, 16, 24]
ARP_DEG = 30.0
TOLERANCE_DEG = 1e-9


def rot_z(p):
    c, s = math.cos(p), math.sin(p)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(p):
    c, s = math.cos(p), math.sin(p)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation(az, el, th):
    a, e, t = (math.radians(v) for v in (az, el, th))
    return rot_z(t) @ rot_x(e - math.pi / 2) @ rot_z(-a)


def geodesic_deg(r1, r2):
    m = r1.T @ r2
    skew = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    return math.degrees(math.atan2(np.linalg.norm(skew) / 2,
                                   (np.trace(m) - 1) / 2))


def iou(a, b):
    iw = min(a[2], b[2]) - max(a[0], b[0]) + 1
    ih = min(a[3], b[3]) - max(a[1], b[1]) + 1
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    union = ((a[2] - a[0] + 1) * (a[3] - a[1] + 1) +
             (b[2] - b[0] + 1) * (b[3] - b[1] + 1) - inter)
    return inter / union


def azimuth_bin(az, n):
    width = 360.0 / n
    return min(int(math.floor(((az + width / 2) % 360.0) / width)), n - 1)


def voc_ap(rec, prec):
    mrec = np.concatenate(([0.0], rec, [1.0]))
    mpre = np.concatenate(([0.0], prec, [0.0]))
    for i in range(len(mpre) - 2, -1, -1):
        mpre[i] = max(mpre[i], mpre[i + 1])
    steps = np.where(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[steps + 1] - mrec[steps]) * mpre[steps + 1]))


def image_id(image):
    return os.path.splitext(os.path.basename(image))[0]


def read_rows(path):
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = [h.strip().lower() for h in next(reader)]
        return [dict(zip(header, (v.strip() for v in row)))
                for row in reader if row]


def read_ground_truth(path):
    out = []
    for r in read_rows(path):
        out.append({
            "image": r["image_id"], "cls": r["class"],
            "box": [float(r[k]) for k in ("x1", "y1", "x2", "y2")],
            "difficult": r["difficult"] == "1",
            "has_view": r["has_viewpoint"] == "1",
            "view": [float(r[k]) for k in ("azimuth", "elevation", "theta")],
        })
    return out


def read_detections(path):
    out = []
    for r in read_rows(path):
        out.append({
            "image": image_id(r["image"]), "cls": r["class"],
            "score": float(r["score"]),
            "box": [float(r[k]) for k in ("x1", "y1", "x2", "y2")],
            "view": [float(r[k]) for k in ("azimuth", "elevation", "theta")],
        })
    return out


def view_correct(det, gt, criterion):
    if not gt["has_view"]:
        return False
    if criterion == "arp":
        err = geodesic_deg(rotation(*gt["view"]), rotation(*det["view"]))
        return err < ARP_DEG - TOLERANCE_DEG
    return azimuth_bin(det["view"][0], criterion) == azimuth_bin(
        gt["view"][0], criterion)


def class_metrics(dets, gts):
    """dets, gts: this class's, in file order."""
    truth = [g for g in gts if not g["difficult"]]
    n_gt = len(truth)
    if n_gt == 0:
        return None
    by_image = {}
    for g in truth:
        by_image.setdefault(g["image"], []).append(g)
    criteria = BINS + ["arp"]
    used = {image: [False] * len(objs) for image, objs in by_image.items()}
    tp = np.zeros(len(dets))
    view = {c: np.zeros(len(dets)) for c in criteria}
    for i, d in enumerate(dets):
        objs = by_image.get(d["image"], [])
        if not objs:
            continue
        overlaps = [iou(d["box"], g["box"]) for g in objs]
        best = int(np.argmax(overlaps))  # first on ties
        if overlaps[best] >= 0.5 and not used[d["image"]][best]:
            used[d["image"]][best] = True
            tp[i] = 1
            for c in criteria:
                view[c][i] = view_correct(d, objs[best], c)
    scores = np.array([d["score"] for d in dets])
    order = np.argsort(-scores, kind="stable")
    count = np.arange(1, len(dets) + 1)
    ctp = np.cumsum(tp[order])
    rec = ctp / n_gt
    out = {"num_ground_truth": n_gt, "num_detections": len(dets),
           "num_true_positives": int(tp.sum()),
           "ap": voc_ap(rec, ctp / count)}
    for c in criteria:
        key = "arp_pi6" if c == "arp" else "avp%d" % c
        out[key] = voc_ap(rec, np.cumsum(view[c][order]) / count)

    errors, no_detection = [], 0
    for g in truth:
        if not g["has_view"]:
            continue
        best, best_key = None, None
        for i, d in enumerate(dets):
            if d["image"] != g["image"]:
                continue
            o = iou(d["box"], g["box"])
            if o <= 0:
                continue
            key = (o, d["score"], -i)
            if best_key is None or key > best_key:
                best, best_key = d, key
        if best is None:
            no_detection += 1
        else:
            errors.append(geodesic_deg(rotation(*g["view"]),
                                       rotation(*best["view"])))
    out["med_err_deg"] = float(np.median(errors)) if errors else None
    out["num_errors"] = len(errors)
    out["num_no_detection"] = no_detection
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ground_truth", required=True)
    parser.add_argument("--detections", required=True)
    args = parser.parse_args()
    gts = read_ground_truth(args.ground_truth)
    dets = read_detections(args.detections)
    per_category = {}
    for cls in CLASSES:
        per_category[cls] = class_metrics(
            [d for d in dets if d["cls"] == cls],
            [g for g in gts if g["cls"] == cls])
    present = [m for m in per_category.values() if m is not None]
    mean = {}
    for key in ["ap"] + ["avp%d" % n for n in BINS] + ["arp_pi6",
                                                       "med_err_deg"]:
        values = [m[key] for m in present if m[key] is not None]
        mean[key] = float(np.mean(values)) if values else None
    json.dump({"per_category": per_category, "mean": mean}, sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
