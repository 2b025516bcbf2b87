#!/usr/bin/python3
"""PyTorch reference for `posereg fit --solver=adam`: reads our HDF5 feature
cache (docs/feature_cache.md) with h5py and trains, per category, the same
pose head with the same schedule, then evaluates the validation MedErr the
same way. Prints one JSON object on stdout.

    /usr/bin/python3 tools/torch_head_trainer.py --cache=train.h5 \
        --val_cache=val.h5 [--hidden=4096,500] [--seed=1] [--threads=2]

What is matched (src/train/head_fitter.cc, network/architecture.cc):
  head      for each hidden size h: Linear -> BatchNorm1d(eps 1e-5,
            momentum 0.1, affine) -> ReLU; then Linear(3) -> pi*tanh
            (axis-angle) or Linear(4) -> L2 normalisation (quaternion);
            Linear weight and bias U(+-1/sqrt(fan_in)) (PyTorch's default,
            ours too), BN gamma 1, beta 0, running mean 0 / var 1.
  init      fc_out.weight *= 0.1 and fc_out.bias at the category's robust
            (Cauchy, scale 0.3 rad) mean rotation: atanh(clip(Log(R)/pi,
            +-0.95)) for axis-angle, the quaternion for quaternions. The
            mean is refined (scipy BFGS) from the candidate (chordal mean,
            up to 64 strided inputs) of least median geodesic distance;
            ours (cost_functions/rotation_averaging.cc, Ceres LM) refines
            from every candidate and keeps the lowest cost: on a category
            spread over most of SO(3) the two can still end at different
            stationary points (--init_heads removes the difference).
  stages    MSE in representation space (stage 1), then the geodesic loss
            |Log(R_gt^T R(y))| (stage 2); per-sample losses averaged over
            the mini-batch.
  optimiser one torch.optim.Adam (betas 0.9/0.999, eps 1e-8) for both
            stages, lr = lr0 / (1 + epoch) restarted per stage; a shuffle
            per epoch (--no_shuffle: cache order, as fit --shuffle=false);
            batches of --batch_size, the last one used when it has >= 2
            rows (BatchNorm in batch mode); --weight_decay: coupled L2 on
            the weight matrices only, as fit's.
  precise BN  after training, every BatchNorm's running statistics are set
            to the population mean and unbiased variance of its input over
            the training features, layer by layer in inference mode.
  evaluation  inference mode; MedErr = median geodesic error in degrees,
            Acc@pi/6 = fraction <= 30 degrees.
What is not matched: the random streams (initial weights, shuffles), so a
seed gives a different but equally distributed run than ours; float32
throughout (ours evaluates the per-sample loss in double).

The timing (train_seconds) covers initialisation, training and precise BN
of each head, not the loading of the cache nor the evaluation, as the
wall_seconds of our fit log.
"""

import argparse
import json
import math
import os
import time

import h5py
import numpy as np
import torch
import torch.nn as nn
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

# ---------------------------------------------------------------------------
# Rotations (numpy, float64).


def quaternion_angle(q, Q):
    """Geodesic angles between unit quaternion q [4] (w, x, y, z) and rows of
    Q [N, 4]."""
    d = np.abs(Q @ q)
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def to_wxyz(rot):
    xyzw = rot.as_quat()
    return np.concatenate([xyzw[..., 3:], xyzw[..., :3]], axis=-1)


def robust_mean_rotation(R, scale=0.3):
    """argmin_R sum_i rho(|Log(R_i^T R)|^2), rho(s) = a^2 log(1 + s / a^2)
    (Ceres's CauchyLoss(a)), started as RobustInitialRotation."""
    n = len(R)
    rots = Rotation.from_matrix(R)
    Q = to_wxyz(rots)
    u, _, vt = np.linalg.svd(R.sum(axis=0))
    chordal = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    candidates = [chordal]
    k_max = min(n, 64)
    candidates += [R[k * n // k_max] for k in range(k_max)]
    best, best_score = None, np.inf
    for c in candidates:
        d = np.sort(quaternion_angle(to_wxyz(Rotation.from_matrix(c)), Q))
        # Weighted median with unit weights: first value whose cumulative
        # count reaches n / 2.
        score = d[int(math.ceil(0.5 * n)) - 1]
        if score < best_score:
            best, best_score = c, score
    start = Rotation.from_matrix(best)
    b = scale * scale

    def cost(delta):
        r = (rots.inv() * start * Rotation.from_rotvec(delta)).magnitude()
        return np.sum(b * np.log1p(r * r / b))

    res = minimize(cost, np.zeros(3), method="BFGS",
                   options={"gtol": 1e-10, "maxiter": 200})
    return (start * Rotation.from_rotvec(res.x)).as_matrix()


def rotvec_targets(R):
    """Log(R) with angle in [0, pi] (scipy: canonical quaternion w >= 0)."""
    return Rotation.from_matrix(R).as_rotvec()


# ---------------------------------------------------------------------------
# Losses (torch, float32).


def axis_angle_to_quaternion(w):
    """[B, 3] -> [B, 4] (w, x, y, z), smooth at w = 0."""
    theta2 = (w * w).sum(-1, keepdim=True)
    theta = torch.sqrt(torch.clamp(theta2, min=1e-30))
    small = theta2 < 1e-8
    # sin(theta/2)/theta and cos(theta/2), Taylor near 0.
    k = torch.where(small, 0.5 - theta2 / 48.0, torch.sin(0.5 * theta) / theta)
    c = torch.where(small, 1.0 - theta2 / 8.0, torch.cos(0.5 * theta))
    return torch.cat([c, k * w], dim=-1)


def relative_angle(q_gt, q):
    """Angle of conj(q_gt) * q (q need not be unit): |Log(R_gt^T R(q))|."""
    gw, gv = q_gt[:, :1], q_gt[:, 1:]
    qw, qv = q[:, :1], q[:, 1:]
    # conj(g) * q = (gw qw + gv.qv, gw qv - qw gv - gv x qv)
    rw = gw * qw + (gv * qv).sum(-1, keepdim=True)
    rv = gw * qv - qw * gv - torch.cross(gv, qv, dim=-1)
    nv = torch.sqrt(torch.clamp((rv * rv).sum(-1), min=1e-30))
    return 2.0 * torch.atan2(nv, rw.squeeze(-1).abs())


def sample_losses(y, target_vec, target_quat, representation, mse):
    if representation == "axis_angle":
        if mse:
            return ((y - target_vec) ** 2).sum(-1)
        return relative_angle(target_quat, axis_angle_to_quaternion(y))
    if mse:
        sign = torch.where((y * target_quat).sum(-1, keepdim=True) < 0, -1.0, 1.0)
        return ((y - sign * target_quat) ** 2).sum(-1)
    return relative_angle(target_quat, y)


# ---------------------------------------------------------------------------
# The head.


class PoseHead(nn.Module):
    def __init__(self, input_dim, hidden, representation):
        super().__init__()
        layers = []
        d = input_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.BatchNorm1d(h, eps=1e-5, momentum=0.1),
                       nn.ReLU()]
            d = h
        self.body = nn.Sequential(*layers)
        self.fc_out = nn.Linear(d, 3 if representation == "axis_angle" else 4)
        self.representation = representation
        for m in self.modules():
            if isinstance(m, nn.Linear):
                bound = 1.0 / math.sqrt(m.in_features)
                nn.init.uniform_(m.weight, -bound, bound)
                nn.init.uniform_(m.bias, -bound, bound)

    def forward(self, x):
        z = self.fc_out(self.body(x))
        if self.representation == "axis_angle":
            return math.pi * torch.tanh(z)
        return z / torch.clamp(z.norm(dim=-1, keepdim=True), min=1e-12)


def initialize_from_mean(head, R_train, scale):
    R = robust_mean_rotation(R_train)
    with torch.no_grad():
        head.fc_out.weight.mul_(scale)
        if head.representation == "axis_angle":
            w = Rotation.from_matrix(R).as_rotvec()
            b = np.arctanh(np.clip(w / math.pi, -0.95, 0.95))
        else:
            b = to_wxyz(Rotation.from_matrix(R))
        head.fc_out.bias.copy_(torch.tensor(b, dtype=torch.float32))
    return R


@torch.no_grad()
def precise_batch_norm(head, X, chunk=1024):
    """Population statistics of every BatchNorm's input, earlier layers in
    inference mode with their already recomputed statistics."""
    head.eval()
    layers = list(head.body)
    n = X.shape[0]
    for k, layer in enumerate(layers):
        if not isinstance(layer, nn.BatchNorm1d):
            continue
        prefix = nn.Sequential(*layers[:k])
        s = torch.zeros(layer.num_features, dtype=torch.float64)
        ss = torch.zeros(layer.num_features, dtype=torch.float64)
        for begin in range(0, n, chunk):
            z = prefix(X[begin:begin + chunk]).double()
            s += z.sum(0)
            ss += (z * z).sum(0)
        mu = s / n
        var = (ss - n * mu * mu) / max(n - 1, 1)
        layer.running_mean.copy_(mu.float())
        layer.running_var.copy_(torch.clamp(var, min=0).float())


@torch.no_grad()
def errors_deg(head, X, R, representation, chunk=1024):
    head.eval()
    out = []
    for begin in range(0, X.shape[0], chunk):
        y = head(X[begin:begin + chunk]).double().numpy()
        if representation == "axis_angle":
            P = Rotation.from_rotvec(y)
        else:
            P = Rotation.from_quat(np.concatenate([y[:, 1:], y[:, :1]], axis=1))
        G = Rotation.from_matrix(R[begin:begin + chunk])
        out.append(np.degrees((G.inv() * P).magnitude()))
    return np.concatenate(out)


def load_our_head(head, path, class_name):
    """Parameters and buffers of /heads/<class> of one of our heads files
    (docs/model_files.md: fc<i>, bn<i>, fc_out with PyTorch layouts)."""
    ours = {}
    with h5py.File(path, "r") as f:
        group = f[f"heads/{class_name}"]
        for kind in ("parameters", "buffers"):
            for name, data in group[kind].items():
                ours[name] = torch.from_numpy(np.asarray(data, dtype=np.float32))
    state = head.state_dict()
    mapped = {}
    for i in range(len(head.body) // 3):
        for ours_layer, torch_index in ((f"fc{i + 1}", 3 * i), (f"bn{i + 1}", 3 * i + 1)):
            for key in ("weight", "bias", "running_mean", "running_var"):
                if f"{ours_layer}.{key}" in ours:
                    mapped[f"body.{torch_index}.{key}"] = ours[f"{ours_layer}.{key}"]
    mapped["fc_out.weight"] = ours["fc_out.weight"]
    mapped["fc_out.bias"] = ours["fc_out.bias"]
    for key, value in state.items():
        if key.endswith("num_batches_tracked"):
            mapped[key] = value
        elif key not in mapped or mapped[key].shape != value.shape:
            raise SystemExit(f"{path}: /heads/{class_name}: no tensor of shape "
                             f"{list(value.shape)} for {key}")
    head.load_state_dict(mapped)


def train_head(args, cls, X, R, Xv, Rv, log, class_name=""):
    seed = args.seed * 7919 + cls
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed * 1000003 + 17)
    start = time.perf_counter()
    head = PoseHead(X.shape[1], args.hidden, args.representation)
    if args.init_heads:
        # The initial head of our fit (e.g. `posereg fit --stage1_epochs=0
        # --stage2_epochs=0`, mean initialisation included): with one batch
        # per epoch (--batch_size >= N) both runs follow the same trajectory
        # up to float rounding, a step-by-step parity check.
        load_our_head(head, args.init_heads, class_name)
    elif args.init_from_mean:
        initialize_from_mean(head, R, args.init_output_scale)
    tvec = torch.tensor(rotvec_targets(R), dtype=torch.float32)
    tquat = torch.tensor(to_wxyz(Rotation.from_matrix(R)), dtype=torch.float32)
    # Coupled L2 weight decay (grad += wd w, as fit --weight_decay) on the
    # weight matrices only (cost_functions::IsPenalised: rank >= 2), not on
    # biases or BatchNorm's scale and shift.
    penalised = [q for q in head.parameters() if q.dim() >= 2]
    others = [q for q in head.parameters() if q.dim() < 2]
    opt = torch.optim.Adam([{"params": penalised, "weight_decay": args.weight_decay},
                            {"params": others, "weight_decay": 0.0}],
                           lr=args.learning_rate, betas=(0.9, 0.999), eps=1e-8)
    n = X.shape[0]
    batch = min(args.batch_size, n)
    stages = [(True, args.stage1_epochs), (False, args.stage2_epochs)]
    if not args.mse_warm_start:
        stages = stages[1:]
    eval_seconds = 0.0
    global_epoch = 0
    last_cost = float("nan")
    for mse, epochs in stages:
        for epoch in range(epochs):
            head.train()
            lr = args.learning_rate / (1.0 + epoch) if args.schedule == "inverse" \
                else args.learning_rate
            for g in opt.param_groups:
                g["lr"] = lr
            order = torch.randperm(n, generator=gen) if args.shuffle else torch.arange(n)
            total, seen = 0.0, 0
            for begin in range(0, n - 1, batch):
                idx = order[begin:begin + batch]
                if len(idx) < 2:
                    break
                y = head(X[idx])
                losses = sample_losses(y, tvec[idx], tquat[idx], args.representation, mse)
                loss = losses.mean()
                opt.zero_grad(set_to_none=False)
                loss.backward()
                opt.step()
                total += float(losses.sum())
                seen += len(idx)
            last_cost = total / max(seen, 1)
            if not math.isfinite(last_cost):
                raise RuntimeError(f"class {cls}: cost {last_cost} at epoch {global_epoch}")
            if args.log_epochs and Xv is not None:
                # Validation as ours logs it (precise BN on a copy of the
                # running statistics), not counted as training time.
                t0 = time.perf_counter()
                saved = {k: v.clone() for k, v in head.state_dict().items()}
                precise_batch_norm(head, X)
                med = float(np.median(errors_deg(head, Xv, Rv, args.representation)))
                head.load_state_dict(saved)
                eval_seconds += time.perf_counter() - t0
                log.append({"epoch": global_epoch, "stage": "mse" if mse else "geodesic",
                            "train_cost": last_cost, "val_mederr_deg": med,
                            "seconds": time.perf_counter() - start - eval_seconds})
            global_epoch += 1
    if args.precise_bn:
        precise_batch_norm(head, X)
    seconds = time.perf_counter() - start - eval_seconds
    return head, seconds, last_cost


def load_cache(path):
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") not in ("posereg.features", b"posereg.features"):
            raise SystemExit(f"{path}: not a posereg feature cache")
        X = np.asarray(f["features"][:], dtype=np.float32)
        R = np.asarray(f["rotations"][:], dtype=np.float64)
        ids = np.asarray(f["class_ids"][:], dtype=np.int64)
        names = [n.decode() if isinstance(n, bytes) else str(n) for n in f["class_names"][:]]
    return X, R, ids, names


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cache", required=True)
    p.add_argument("--val_cache", required=True)
    p.add_argument("--hidden", default="4096,500")
    p.add_argument("--representation", default="axis_angle",
                   choices=["axis_angle", "quaternion"])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--stage1_epochs", type=int, default=10)
    p.add_argument("--stage2_epochs", type=int, default=10)
    p.add_argument("--batch_size", type=int, default=64)
    p.add_argument("--learning_rate", type=float, default=1e-3)
    p.add_argument("--schedule", default="inverse", choices=["inverse", "constant"])
    p.add_argument("--weight_decay", type=float, default=0.0,
                   help="L2 on the weight matrices (fit --weight_decay)")
    p.add_argument("--no_shuffle", dest="shuffle", action="store_false",
                   help="rows in cache order every epoch (ours: fit --shuffle=false; parity "
                        "checks)")
    p.add_argument("--init_output_scale", type=float, default=0.1)
    p.add_argument("--no_init_from_mean", dest="init_from_mean", action="store_false")
    p.add_argument("--no_mse_warm_start", dest="mse_warm_start", action="store_false")
    p.add_argument("--no_precise_bn", dest="precise_bn", action="store_false",
                   help="evaluate with the running averages instead (diagnosis)")
    p.add_argument("--log_epochs", action="store_true",
                   help="validation MedErr after every epoch (excluded from the time)")
    p.add_argument("--init_heads", default="",
                   help="start from the heads in this file of ours instead of an own "
                        "initialisation (parity checks)")
    p.add_argument("--threads", type=int, default=os.cpu_count())
    args = p.parse_args()
    args.hidden = [int(h) for h in args.hidden.split(",")] if args.hidden != "none" else []
    torch.set_num_threads(args.threads)

    wall_start = time.perf_counter()
    X, R, ids, names = load_cache(args.cache)
    Xv, Rv, idsv, namesv = load_cache(args.val_cache)
    if namesv != names or Xv.shape[1] != X.shape[1]:
        raise SystemExit("training and validation caches differ in classes or feature dimension")
    load_seconds = time.perf_counter() - wall_start
    classes = []
    for cls, name in enumerate(names):
        rows = np.nonzero(ids == cls)[0]
        if len(rows) == 0:
            continue
        vrows = np.nonzero(idsv == cls)[0]
        Xc = torch.from_numpy(np.ascontiguousarray(X[rows]))
        Xvc = torch.from_numpy(np.ascontiguousarray(Xv[vrows])) if len(vrows) else None
        log = []
        head, seconds, cost = train_head(args, cls, Xc, R[rows], Xvc, Rv[vrows], log, name)
        entry = {"class": name, "num_train": int(len(rows)), "num_val": int(len(vrows)),
                 "train_seconds": round(seconds, 3), "final_train_cost": cost}
        if len(vrows):
            e = errors_deg(head, Xvc, Rv[vrows], args.representation)
            entry["mederr_deg"] = float(np.median(e))
            entry["acc_pi6"] = float(np.mean(e <= 30.0))
        if log:
            entry["curve"] = log
        classes.append(entry)
    with_val = [c for c in classes if "mederr_deg" in c]
    print(json.dumps({
        "impl": "pytorch", "torch": torch.__version__, "threads": torch.get_num_threads(),
        "seed": args.seed, "hidden": args.hidden, "representation": args.representation,
        "stage1_epochs": args.stage1_epochs, "stage2_epochs": args.stage2_epochs,
        "batch_size": args.batch_size, "learning_rate": args.learning_rate,
        "precise_bn": args.precise_bn,
        "classes": classes,
        "mean_mederr_deg": float(np.mean([c["mederr_deg"] for c in with_val])) if with_val else None,
        "train_seconds": round(sum(c["train_seconds"] for c in classes), 3),
        "load_seconds": round(load_seconds, 3),
        "wall_seconds": round(time.perf_counter() - wall_start, 3),
        "load_average": open("/proc/loadavg").read().split()[:3],
    }))


if __name__ == "__main__":
    main()
