#!/usr/bin/python3
"""PyTorch reference fixtures for the network library (tests/fixtures/network/).

Run from the repository root with the system Python (torch 1.13, h5py, onnx):
    /usr/bin/python3 tools/make_network_fixtures.py

Writes, deterministically (fixed seeds, float64 references):
  vggm_tiny.json          a small VGG-M-shaped network in OUR architecture
                          format: conv+ReLU+LRN+maxpool(ceil), conv, grouped
                          conv, fc+dropout (eval: identity)
  pose_head_tiny.json     a pose head FC->BN1d->ReLU->FC->BN1d->ReLU->FC3->pi*tanh
  vggm_tiny_parity.h5     input, initial parameters, forward outputs (a few
                          layers and the final output), gradients of every
                          parameter and of the input for L = 0.5 sum(y^2) in
                          inference mode, parameters after 3 Adam steps
  pose_head_parity.h5     input, target, initial parameters/buffers, training
                          mode forward, gradients of L = 0.5 sum((y - t)^2),
                          running statistics after one forward, parameters and
                          buffers after 3 Adam steps (with L2 weight decay),
                          inference-mode output after the steps
  vggm_tiny.onnx          the float32 vggm_tiny exported to ONNX (opset 11)
  vggm_tiny_gemm_transposed.onnx
                          the same with fc7's Gemm stored untransposed
                          (transB = 0, weight [in, out]) to test that layout
  pose_head_tiny.onnx     the head (inference mode, non-trivial running stats)
  vggm_tiny.prototxt / vggm_tiny.caffemodel
                          the same vggm_tiny as a Caffe model (binary protobuf
                          written by hand below; no Caffe needed)
  pose_head_tiny.prototxt / pose_head_tiny.caffemodel
                          the head as Caffe BatchNorm (+ scale factor 2) + Scale

Conventions checked against ours: torch.nn.LocalResponseNorm(size, alpha,
beta, k) computes b = a / (k + alpha/size * sum_window a^2)^beta, i.e. it
divides alpha by size like Caffe, which is also our "lrn" layer. MaxPool2d
with ceil_mode=True and no padding equals Caffe's ceil rounding.
"""

import json
import os
import struct

import h5py
import numpy as np
import onnx
import onnx.numpy_helper
import torch
import torch.nn as nn

OUT_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..",
                       "tests", "fixtures", "network")

LRN = dict(size=5, alpha=0.5, beta=0.75, k=2.0)

# ---------------------------------------------------------------------------
# vggm_tiny: input [3, 66, 66]
#   conv1 8@7x7/2 -> 30x30, relu, lrn, pool 3/2 ceil -> 15x15 (floor: 14)
#   conv2 12@5x5/2 pad 1 -> 7x7, relu, lrn, pool 3/2 ceil -> 3x3
#   conv3 16@3x3 pad 1, relu, conv4 16@3x3 pad 1 groups 2, relu,
#   conv5 16@3x3 pad 1, relu, pool5 2/2 ceil -> 2x2 (floor: 1x1)
#   fc6 64->32, relu, drop6, fc7 32->32, relu, drop7, fc8 32->10
VGGM_TINY_ARCH = {
    "name": "vggm_tiny",
    "input": [3, 66, 66],
    "seed": 7,
    "layers": [
        {"name": "conv1", "type": "convolution", "num_output": 8, "kernel": 7,
         "stride": 2, "pad": 0},
        {"name": "relu1", "type": "relu"},
        {"name": "norm1", "type": "lrn", "local_size": LRN["size"],
         "alpha": LRN["alpha"], "beta": LRN["beta"], "k": LRN["k"]},
        {"name": "pool1", "type": "max_pool", "kernel": 3, "stride": 2,
         "pad": 0, "round": "ceil"},
        {"name": "conv2", "type": "convolution", "num_output": 12, "kernel": 5,
         "stride": 2, "pad": 1},
        {"name": "relu2", "type": "relu"},
        {"name": "norm2", "type": "lrn", "local_size": LRN["size"],
         "alpha": LRN["alpha"], "beta": LRN["beta"], "k": LRN["k"]},
        {"name": "pool2", "type": "max_pool", "kernel": 3, "stride": 2,
         "pad": 0, "round": "ceil"},
        {"name": "conv3", "type": "convolution", "num_output": 16, "kernel": 3,
         "stride": 1, "pad": 1},
        {"name": "relu3", "type": "relu"},
        {"name": "conv4", "type": "convolution", "num_output": 16, "kernel": 3,
         "stride": 1, "pad": 1, "groups": 2},
        {"name": "relu4", "type": "relu"},
        {"name": "conv5", "type": "convolution", "num_output": 16, "kernel": 3,
         "stride": 1, "pad": 1},
        {"name": "relu5", "type": "relu"},
        {"name": "pool5", "type": "max_pool", "kernel": 2, "stride": 2,
         "pad": 0, "round": "ceil"},
        {"name": "fc6", "type": "inner_product", "num_output": 32},
        {"name": "relu6", "type": "relu"},
        {"name": "drop6", "type": "dropout", "ratio": 0.5},
        {"name": "fc7", "type": "inner_product", "num_output": 32},
        {"name": "relu7", "type": "relu"},
        {"name": "drop7", "type": "dropout", "ratio": 0.5},
        {"name": "fc8", "type": "inner_product", "num_output": 10},
    ],
}

HEAD_ARCH = {
    "name": "pose_head_tiny",
    "input": [16],
    "seed": 3,
    "layers": [
        {"name": "fc1", "type": "inner_product", "num_output": 32},
        {"name": "bn1", "type": "batch_norm", "momentum": 0.1,
         "epsilon": 1e-5},
        {"name": "relu1", "type": "relu"},
        {"name": "fc2", "type": "inner_product", "num_output": 12},
        {"name": "bn2", "type": "batch_norm", "momentum": 0.1,
         "epsilon": 1e-5},
        {"name": "relu2", "type": "relu"},
        {"name": "fc_out", "type": "inner_product", "num_output": 3},
        {"name": "pose", "type": "scaled_tanh", "scale": float(np.pi)},
    ],
}


class VggmTiny(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 8, 7, stride=2)
        self.relu1 = nn.ReLU()
        self.norm1 = nn.LocalResponseNorm(**LRN)
        self.pool1 = nn.MaxPool2d(3, stride=2, ceil_mode=True)
        self.conv2 = nn.Conv2d(8, 12, 5, stride=2, padding=1)
        self.relu2 = nn.ReLU()
        self.norm2 = nn.LocalResponseNorm(**LRN)
        self.pool2 = nn.MaxPool2d(3, stride=2, ceil_mode=True)
        self.conv3 = nn.Conv2d(12, 16, 3, padding=1)
        self.relu3 = nn.ReLU()
        self.conv4 = nn.Conv2d(16, 16, 3, padding=1, groups=2)
        self.relu4 = nn.ReLU()
        self.conv5 = nn.Conv2d(16, 16, 3, padding=1)
        self.relu5 = nn.ReLU()
        self.pool5 = nn.MaxPool2d(2, stride=2, ceil_mode=True)
        self.fc6 = nn.Linear(64, 32)
        self.relu6 = nn.ReLU()
        self.drop6 = nn.Dropout(0.5)
        self.fc7 = nn.Linear(32, 32)
        self.relu7 = nn.ReLU()
        self.drop7 = nn.Dropout(0.5)
        self.fc8 = nn.Linear(32, 10)
        self.order = [l["name"] for l in VGGM_TINY_ARCH["layers"]]

    def forward(self, x, outputs=None):
        for name in self.order:
            if name == "fc6":
                x = torch.flatten(x, 1)
            x = getattr(self, name)(x)
            if outputs is not None:
                outputs[name] = x
        return x


class PoseHeadTiny(nn.Module):
    def __init__(self):
        super().__init__()
        self.fc1 = nn.Linear(16, 32)
        self.bn1 = nn.BatchNorm1d(32, eps=1e-5, momentum=0.1)
        self.fc2 = nn.Linear(32, 12)
        self.bn2 = nn.BatchNorm1d(12, eps=1e-5, momentum=0.1)
        self.fc_out = nn.Linear(12, 3)

    def forward(self, x):
        x = torch.relu(self.bn1(self.fc1(x)))
        x = torch.relu(self.bn2(self.fc2(x)))
        return np.pi * torch.tanh(self.fc_out(x))


def write_json(name, arch):
    with open(os.path.join(OUT_DIR, name), "w") as f:
        f.write(json.dumps(arch, indent=1) + "\n")


def put(h5, name, array):
    # float32 storage: inputs and parameters are float32-representable (see
    # round_to_float32); references computed in float64 lose ~6e-8 relative.
    array = np.ascontiguousarray(np.asarray(array, dtype=np.float32))
    h5.create_dataset(name, data=array, compression="gzip",
                      compression_opts=6, shuffle=True)


def round_to_float32(model):
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(p.float().double())


def params_of(model):
    return {k: v.detach().numpy().copy() for k, v in model.named_parameters()}


def buffers_of(model):
    return {k: v.detach().numpy().copy() for k, v in model.named_buffers()
            if not k.endswith("num_batches_tracked")}


def adam(model, lr, weight_decay):
    return torch.optim.Adam(model.parameters(), lr=lr, betas=(0.9, 0.999),
                            eps=1e-8, weight_decay=weight_decay)


def make_vggm_tiny():
    torch.manual_seed(1234)
    model = VggmTiny().double()
    # Larger biases than PyTorch's default so that ReLUs and max-pool
    # windows see both signs clearly (ties and kinks away from the data).
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith("bias"):
                p.uniform_(-0.2, 0.4)
    round_to_float32(model)
    model.eval()  # dropout = identity; no BatchNorm here
    x = (torch.randn(2, 3, 66, 66) * 2.0).double()
    x.requires_grad_(True)
    initial = params_of(model)
    outputs = {}
    y = model(x, outputs)
    loss = 0.5 * (y ** 2).sum()
    model.zero_grad()
    loss.backward()
    grads = {k: v.grad.detach().numpy().copy()
             for k, v in model.named_parameters()}

    lr, wd = 1e-3, 0.0
    opt = adam(model, lr, wd)
    for _ in range(3):
        opt.zero_grad()
        out = model(x.detach())
        (0.5 * (out ** 2).sum()).backward()
        opt.step()
    after = params_of(model)

    with h5py.File(os.path.join(OUT_DIR, "vggm_tiny_parity.h5"), "w") as h5:
        h5.attrs["loss"] = "L = 0.5 * sum(y^2), inference mode"
        put(h5, "input", x.detach().numpy())
        put(h5, "input_gradient", x.grad.numpy())
        for k, v in initial.items():
            put(h5, "initial/parameters/" + k, v)
        h5.create_group("initial/buffers")
        # Our activation of a conv layer followed by an in-place ReLU holds
        # the ReLU output, so compare layers whose output is not overwritten.
        for name in ["pool1", "pool2", "conv4", "pool5", "fc7",
                     "fc8"]:
            put(h5, "outputs/" + name, outputs[name].detach().numpy())
        put(h5, "loss", np.array([loss.item()]))
        for k, v in grads.items():
            put(h5, "gradients/" + k, v)
        g = h5.create_group("adam")
        g.attrs["lr"] = lr
        g.attrs["weight_decay"] = wd
        g.attrs["steps"] = 3
        for k, v in after.items():
            put(h5, "adam/parameters/" + k, v)
    return initial


def make_pose_head():
    torch.manual_seed(99)
    model = PoseHeadTiny().double()
    round_to_float32(model)
    model.train()
    x = (torch.randn(8, 16) * 1.5).double()
    target = ((torch.rand(8, 3) - 0.5) * 2.0).double()
    initial_p = params_of(model)
    initial_b = buffers_of(model)
    y = model(x)
    loss = 0.5 * ((y - target) ** 2).sum()
    model.zero_grad()
    loss.backward()
    grads = {k: v.grad.detach().numpy().copy()
             for k, v in model.named_parameters()}
    after_one_forward = buffers_of(model)

    # Fresh copy for the Adam run (so running statistics start from the
    # initial values again).
    torch.manual_seed(99)
    model = PoseHeadTiny().double()
    round_to_float32(model)
    model.train()
    lr, wd = 1e-3, 1e-2
    opt = adam(model, lr, wd)
    for _ in range(3):
        opt.zero_grad()
        out = model(x)
        (0.5 * ((out - target) ** 2).sum()).backward()
        opt.step()
    after_p = params_of(model)
    after_b = buffers_of(model)
    model.eval()
    with torch.no_grad():
        y_eval = model(x)

    with h5py.File(os.path.join(OUT_DIR, "pose_head_parity.h5"), "w") as h5:
        h5.attrs["loss"] = "L = 0.5 * sum((y - target)^2), training mode"
        put(h5, "input", x.numpy())
        put(h5, "target", target.numpy())
        for k, v in initial_p.items():
            put(h5, "initial/parameters/" + k, v)
        for k, v in initial_b.items():
            put(h5, "initial/buffers/" + k, v)
        put(h5, "output_train", y.detach().numpy())
        put(h5, "loss", np.array([loss.item()]))
        for k, v in grads.items():
            put(h5, "gradients/" + k, v)
        for k, v in after_one_forward.items():
            put(h5, "after_forward/buffers/" + k, v)
        g = h5.create_group("adam")
        g.attrs["lr"] = lr
        g.attrs["weight_decay"] = wd
        g.attrs["steps"] = 3
        for k, v in after_p.items():
            put(h5, "adam/parameters/" + k, v)
        for k, v in after_b.items():
            put(h5, "adam/buffers/" + k, v)
        put(h5, "adam/output_eval", y_eval.numpy())
    return model  # trained, with non-trivial running statistics


# ---------------------------------------------------------------------------
# ONNX


class OnnxLrnFunction(torch.autograd.Function):
    """Local response normalisation exported as the single ONNX LRN op.

    torch.onnx traces nn.LocalResponseNorm into ~40 primitive ops (Pad,
    AveragePool, If, ...) that OpenCV 4.6's importer cannot parse; ONNX's LRN
    has the same definition (alpha divided by size, window centred on c)."""

    @staticmethod
    def forward(ctx, x, size, alpha, beta, k):
        return torch.nn.functional.local_response_norm(x, size, alpha, beta, k)

    @staticmethod
    def symbolic(g, x, size, alpha, beta, k):
        return g.op("LRN", x, size_i=size, alpha_f=alpha, beta_f=beta,
                    bias_f=k)


class OnnxLrn(nn.Module):
    def forward(self, x):
        return OnnxLrnFunction.apply(x, LRN["size"], LRN["alpha"],
                                     LRN["beta"], LRN["k"])


def export_onnx(model, example, path):
    torch.onnx.export(model, example, path, opset_version=11,
                      input_names=["data"], output_names=["output"],
                      do_constant_folding=True)


def transpose_one_gemm(src, dst, weight_name):
    """Rewrites the Gemm using initializer `weight_name` as transB = 0 with
    the weight stored [in, out] (same function, the other ONNX layout)."""
    m = onnx.load(src)
    inits = {i.name: i for i in m.graph.initializer}
    done = False
    for node in m.graph.node:
        if node.op_type == "Gemm" and node.input[1] == weight_name:
            attrs = [a for a in node.attribute if a.name != "transB"]
            del node.attribute[:]
            node.attribute.extend(attrs)
            node.attribute.append(onnx.helper.make_attribute("transB", 0))
            w = onnx.numpy_helper.to_array(inits[weight_name]).T.copy()
            inits[weight_name].CopyFrom(
                onnx.numpy_helper.from_array(w, weight_name))
            done = True
    assert done, "no Gemm with weight " + weight_name
    onnx.checker.check_model(m)
    onnx.save(m, dst)


# ---------------------------------------------------------------------------
# Caffe: a minimal protobuf writer for NetParameter (caffe.proto field
# numbers: NetParameter.name = 1, .layer = 100; LayerParameter.name = 1,
# .type = 2, .blobs = 7; BlobProto.shape = 7, .data = 5 (packed float);
# BlobShape.dim = 1 (packed int64)).


def varint(n):
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def field_bytes(number, payload):  # wire type 2 (length-delimited)
    return varint((number << 3) | 2) + varint(len(payload)) + payload


def blob_proto(array):
    array = np.asarray(array, dtype=np.float32)
    dims = b"".join(varint(int(d)) for d in array.shape)
    shape = field_bytes(1, dims)  # BlobShape.dim, packed
    data = field_bytes(5, array.astype("<f4").tobytes())
    return field_bytes(7, shape) + data


def layer_proto(name, type_name, blobs):
    body = field_bytes(1, name.encode()) + field_bytes(2, type_name.encode())
    for b in blobs:
        body += field_bytes(7, blob_proto(b))
    return field_bytes(100, body)


def write_caffemodel(path, net_name, layers):
    data = field_bytes(1, net_name.encode())
    for name, type_name, blobs in layers:
        data += layer_proto(name, type_name, blobs)
    with open(path, "wb") as f:
        f.write(data)


def vggm_tiny_prototxt():
    lines = ['name: "vggm_tiny"', 'input: "data"',
             "input_shape { dim: 1 dim: 3 dim: 66 dim: 66 }"]
    bottom = "data"
    for l in VGGM_TINY_ARCH["layers"]:
        n, t = l["name"], l["type"]
        if t == "convolution":
            p = ("convolution_param {{ num_output: {} kernel_size: {} "
                 "stride: {} pad: {} group: {} }}").format(
                     l["num_output"], l["kernel"], l["stride"], l["pad"],
                     l.get("groups", 1))
            lines.append('layer {{ name: "{0}" type: "Convolution" '
                         'bottom: "{1}" top: "{0}" {2} }}'.format(n, bottom, p))
            bottom = n
        elif t == "relu":
            lines.append('layer {{ name: "{0}" type: "ReLU" bottom: "{1}" '
                         'top: "{1}" }}'.format(n, bottom))
        elif t == "lrn":
            lines.append(
                'layer {{ name: "{0}" type: "LRN" bottom: "{1}" top: "{0}" '
                "lrn_param {{ local_size: {2} alpha: {3} beta: {4} k: {5} }} }}"
                .format(n, bottom, l["local_size"], l["alpha"], l["beta"],
                        l["k"]))
            bottom = n
        elif t == "max_pool":
            lines.append(
                'layer {{ name: "{0}" type: "Pooling" bottom: "{1}" top: "{0}" '
                "pooling_param {{ pool: MAX kernel_size: {2} stride: {3} }} }}"
                .format(n, bottom, l["kernel"], l["stride"]))
            bottom = n
        elif t == "inner_product":
            lines.append(
                'layer {{ name: "{0}" type: "InnerProduct" bottom: "{1}" '
                'top: "{0}" inner_product_param {{ num_output: {2} }} }}'
                .format(n, bottom, l["num_output"]))
            bottom = n
        elif t == "dropout":
            lines.append(
                'layer {{ name: "{0}" type: "Dropout" bottom: "{1}" top: "{1}" '
                "dropout_param {{ dropout_ratio: {2} }} }}".format(
                    n, bottom, l["ratio"]))
    return "\n".join(lines) + "\n"


def head_prototxt():
    return "\n".join([
        'name: "pose_head_tiny"', 'input: "data"',
        "input_shape { dim: 1 dim: 16 }",
        'layer { name: "fc1" type: "InnerProduct" bottom: "data" top: "fc1" '
        "inner_product_param { num_output: 32 } }",
        'layer { name: "bn1" type: "BatchNorm" bottom: "fc1" top: "bn1" '
        "batch_norm_param { use_global_stats: true eps: 1e-5 } }",
        'layer { name: "bn1_scale" type: "Scale" bottom: "bn1" top: "bn1" '
        "scale_param { bias_term: true } }",
        'layer { name: "relu1" type: "ReLU" bottom: "bn1" top: "bn1" }',
        'layer { name: "fc2" type: "InnerProduct" bottom: "bn1" top: "fc2" '
        "inner_product_param { num_output: 12 } }",
        'layer { name: "bn2" type: "BatchNorm" bottom: "fc2" top: "bn2" '
        "batch_norm_param { use_global_stats: true eps: 1e-5 } }",
        'layer { name: "bn2_scale" type: "Scale" bottom: "bn2" top: "bn2" '
        "scale_param { bias_term: true } }",
        'layer { name: "relu2" type: "ReLU" bottom: "bn2" top: "bn2" }',
        'layer { name: "fc_out" type: "InnerProduct" bottom: "bn2" '
        'top: "fc_out" inner_product_param { num_output: 3 } }',
        'layer { name: "tanh" type: "TanH" bottom: "fc_out" top: "tanh" }',
        'layer { name: "pose" type: "Power" bottom: "tanh" top: "pose" '
        "power_param { power: 1 scale: %.17g shift: 0 } }" % np.pi,
    ]) + "\n"


def make_caffe(vggm_params, head):
    with open(os.path.join(OUT_DIR, "vggm_tiny.prototxt"), "w") as f:
        f.write(vggm_tiny_prototxt())
    layers = []
    for l in VGGM_TINY_ARCH["layers"]:
        if l["type"] in ("convolution", "inner_product"):
            n = l["name"]
            layers.append((n, "Convolution" if l["type"] == "convolution"
                           else "InnerProduct",
                           [vggm_params[n + ".weight"],
                            vggm_params[n + ".bias"]]))
    write_caffemodel(os.path.join(OUT_DIR, "vggm_tiny.caffemodel"),
                     "vggm_tiny", layers)

    # Caffe's BatchNorm stores mean * s, var * s and the factor s; a Scale
    # layer holds gamma and beta. s = 2 exercises the factor.
    p = params_of(head)
    b = buffers_of(head)
    s = 2.0
    layers = []
    for i in (1, 2):
        layers.append(("fc%d" % i, "InnerProduct",
                       [p["fc%d.weight" % i], p["fc%d.bias" % i]]))
        layers.append(("bn%d" % i, "BatchNorm",
                       [b["bn%d.running_mean" % i] * s,
                        b["bn%d.running_var" % i] * s, np.array([s])]))
        layers.append(("bn%d_scale" % i, "Scale",
                       [p["bn%d.weight" % i], p["bn%d.bias" % i]]))
    layers.append(("fc_out", "InnerProduct",
                   [p["fc_out.weight"], p["fc_out.bias"]]))
    with open(os.path.join(OUT_DIR, "pose_head_tiny.prototxt"), "w") as f:
        f.write(head_prototxt())
    write_caffemodel(os.path.join(OUT_DIR, "pose_head_tiny.caffemodel"),
                     "pose_head_tiny", layers)


def main():
    os.makedirs(OUT_DIR, exist_ok=True)
    torch.use_deterministic_algorithms(True)
    write_json("vggm_tiny.json", VGGM_TINY_ARCH)
    write_json("pose_head_tiny.json", HEAD_ARCH)
    vggm_params = make_vggm_tiny()
    head = make_pose_head()

    # ONNX models in float32 with the fixtures' initial (vggm) and trained
    # (head) weights.
    vggm = VggmTiny()
    vggm.load_state_dict({k: torch.tensor(v, dtype=torch.float32)
                          for k, v in vggm_params.items()})
    vggm.eval()
    vggm.norm1 = OnnxLrn()
    vggm.norm2 = OnnxLrn()
    onnx_path = os.path.join(OUT_DIR, "vggm_tiny.onnx")
    export_onnx(vggm, torch.zeros(1, 3, 66, 66), onnx_path)
    transpose_one_gemm(onnx_path,
                       os.path.join(OUT_DIR, "vggm_tiny_gemm_transposed.onnx"),
                       "fc7.weight")
    head_f = PoseHeadTiny()
    head_f.load_state_dict({k: v.float() for k, v in head.state_dict().items()})
    head_f.eval()
    export_onnx(head_f, torch.zeros(1, 16),
                os.path.join(OUT_DIR, "pose_head_tiny.onnx"))
    make_caffe(vggm_params, head)

    total = sum(os.path.getsize(os.path.join(OUT_DIR, f))
                for f in os.listdir(OUT_DIR))
    print("wrote fixtures to %s (%.1f KB)" % (OUT_DIR, total / 1024.0))


if __name__ == "__main__":
    main()
