#!/usr/bin/env python3
"""Trains storey's segmentation network on the simulator's camera views and writes it as
ONNX: crates/perceive/models/elevator-seg.onnx (input [1, 1, 120, 160], output
[1, 3, 480, 640] logits of background, elevator_door, robot; the contract of
storey_perceive::OnnxSegmenter).

Not run by CI. In a virtual environment:

    python3 -m venv .venv && .venv/bin/pip install "jax[cpu]" onnx numpy
    cargo run --release -p storey-perceive --example segmentation_dataset -- /tmp/segdata 4000 1
    .venv/bin/python scripts/train_segmenter.py /tmp/segdata crates/perceive/models/elevator-seg.onnx

The network: a small encoder-decoder (three stride-2 convolutions down to 15 x 20, a
dilated one there, three bilinear x2 upsamplings each joined with the encoder's features
of that size, a 1x1 classifier, and a bilinear x4 upsampling to the camera's 640 x 480),
all 3x3 convolutions with ReLU. About 52 k weights, 209 kB. Trained with Adam on a
class-weighted cross-entropy, with flips, gain, offset and noise as augmentation. The
JAX forward pass and the ONNX graph are the same operators (the upsampling is ONNX
Resize's half_pixel linear, written out), and the script checks the written file with
onnx's reference evaluator against the JAX forward before it exits.
"""

import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

MEAN, STD = 0.45, 0.25
LABELS = "background,elevator_door,robot"
# (name, in, out, stride, dilation) of the 3x3 convolutions, and where each decoder
# stage joins the encoder.
ENCODER = [("e1", 1, 8, 1, 1), ("e2", 8, 16, 2, 1), ("e3", 16, 32, 2, 1), ("e4", 32, 32, 2, 1), ("e5", 32, 32, 1, 2)]
DECODER = [("d3", 32 + 32, 32, "e3"), ("d2", 32 + 16, 16, "e2"), ("d1", 16 + 8, 8, "e1")]
CLASSES = 3


def init(key):
    params = {}
    shapes = [(n, i, o, 3) for n, i, o, _, _ in ENCODER] + [(n, i, o, 3) for n, i, o, _ in DECODER]
    shapes.append(("cls", 8, CLASSES, 1))
    for name, i, o, k in shapes:
        key, sub = jax.random.split(key)
        params[name] = {
            "w": jax.random.normal(sub, (o, i, k, k)) * np.sqrt(2.0 / (i * k * k)),
            "b": jnp.zeros((o,)),
        }
    return params


def conv(x, p, stride=1, dilation=1):
    k = p["w"].shape[-1]
    pad = dilation * (k - 1) // 2
    y = jax.lax.conv_general_dilated(
        x, p["w"], (stride, stride), [(pad, pad), (pad, pad)], rhs_dilation=(dilation, dilation),
        dimension_numbers=("NCHW", "OIHW", "NCHW"))
    return y + p["b"][None, :, None, None]


def up(x, f):
    """ONNX Resize, mode linear, half_pixel, by an integer factor f along H and W."""
    for axis in (2, 3):
        n = x.shape[axis]
        s = (jnp.arange(n * f) + 0.5) / f - 0.5
        s = jnp.clip(s, 0, n - 1)
        lo = jnp.floor(s).astype(jnp.int32)
        hi = jnp.minimum(lo + 1, n - 1)
        w = s - lo
        shape = [1, 1, 1, 1]
        shape[axis] = n * f
        w = w.reshape(shape)
        x = jnp.take(x, lo, axis=axis) * (1 - w) + jnp.take(x, hi, axis=axis) * w
    return x


def forward(params, x, full=False):
    feats = {}
    h = x
    for name, _, _, stride, dil in ENCODER:
        h = jax.nn.relu(conv(h, params[name], stride, dil))
        feats[name] = h
    for name, _, _, skip in DECODER:
        h = up(h, 2)
        h = jnp.concatenate([h, feats[skip]], axis=1)
        h = jax.nn.relu(conv(h, params[name]))
    logits = conv(h, params["cls"])
    return up(logits, 4) if full else logits


def loss_fn(params, x, y, weights):
    logits = forward(params, x)
    logp = jax.nn.log_softmax(logits, axis=1)
    onehot = jax.nn.one_hot(y, CLASSES, axis=1)
    w = weights[y]
    return -(jnp.sum(logp * onehot, axis=1) * w).sum() / w.sum()


def adam(params, grads, state, lr, t, b1=0.9, b2=0.999, eps=1e-8):
    m, v = state
    m = jax.tree_util.tree_map(lambda m, g: b1 * m + (1 - b1) * g, m, grads)
    v = jax.tree_util.tree_map(lambda v, g: b2 * v + (1 - b2) * g * g, v, grads)
    mh = jax.tree_util.tree_map(lambda m: m / (1 - b1 ** t), m)
    vh = jax.tree_util.tree_map(lambda v: v / (1 - b2 ** t), v)
    params = jax.tree_util.tree_map(lambda p, m, v: p - lr * m / (jnp.sqrt(v) + eps), params, mh, vh)
    return params, (m, v)


@jax.jit
def step(params, state, x, y, weights, lr, t):
    loss, grads = jax.value_and_grad(loss_fn)(params, x, y, weights)
    params, state = adam(params, grads, state, lr, t)
    return params, state, loss


@jax.jit
def predict(params, x):
    return jnp.argmax(forward(params, x), axis=1)


def normalise(images):
    return ((images.astype(np.float32) / 255.0 - MEAN) / STD)[:, None]


def augment(rng, images, labels):
    images = images.astype(np.float32)
    flip = rng.random(len(images)) < 0.5
    images[flip] = images[flip, :, ::-1]
    labels = labels.copy()
    labels[flip] = labels[flip, :, ::-1]
    gain = rng.uniform(0.7, 1.3, (len(images), 1, 1))
    offset = rng.uniform(-20, 20, (len(images), 1, 1))
    noise = rng.normal(0, rng.uniform(0, 4), images.shape)
    images = np.clip(images * gain + offset + noise, 0, 255)
    return images, labels


def iou(pred, truth):
    out = []
    for c in (1, 2):
        inter = np.logical_and(pred == c, truth == c).sum()
        union = np.logical_or(pred == c, truth == c).sum()
        out.append(inter / max(union, 1))
    return out


def export(params, path):
    nodes, inits = [], []

    def conv_node(name, x, stride, dil, pad):
        w, b = np.asarray(params[name]["w"], np.float32), np.asarray(params[name]["b"], np.float32)
        inits.append(numpy_helper.from_array(w, f"{name}.w"))
        inits.append(numpy_helper.from_array(b, f"{name}.b"))
        k = w.shape[-1]
        nodes.append(helper.make_node(
            "Conv", [x, f"{name}.w", f"{name}.b"], [name], name=name, kernel_shape=[k, k],
            strides=[stride, stride], dilations=[dil, dil], pads=[pad] * 4))
        return name

    def relu(x):
        nodes.append(helper.make_node("Relu", [x], [x + ".relu"], name=x + ".relu"))
        return x + ".relu"

    def resize(x, f, name):
        scales = f"scales{f}"
        if scales not in [i.name for i in inits]:
            inits.append(numpy_helper.from_array(np.array([1, 1, f, f], np.float32), scales))
        nodes.append(helper.make_node(
            "Resize", [x, "", scales], [name], name=name, mode="linear",
            coordinate_transformation_mode="half_pixel"))
        return name

    h, feats = "image", {}
    for name, _, _, stride, dil in ENCODER:
        h = relu(conv_node(name, h, stride, dil, dil))
        feats[name] = h
    for name, _, _, skip in DECODER:
        u = resize(h, 2, name + ".up")
        nodes.append(helper.make_node("Concat", [u, feats[skip]], [name + ".cat"], name=name + ".cat", axis=1))
        h = relu(conv_node(name, name + ".cat", 1, 1, 1))
    cls = conv_node("cls", h, 1, 1, 0)
    resize(cls, 4, "logits")
    graph = helper.make_graph(
        nodes, "elevator-seg",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 1, 120, 160])],
        [helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, CLASSES, 480, 640])],
        inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="storey")
    model.ir_version = 8
    helper.set_model_props(model, {"storey.mean": str(MEAN), "storey.std": str(STD), "storey.labels": LABELS})
    onnx.checker.check_model(model)
    onnx.save(model, path)
    return model


def main():
    data, out = sys.argv[1], sys.argv[2]
    epochs = int(sys.argv[3]) if len(sys.argv) > 3 else 30
    meta = json.load(open(f"{data}/meta.json"))
    n, h, w = meta["count"], meta["height"], meta["width"]
    images = np.fromfile(f"{data}/images.u8", np.uint8).reshape(n, h, w)
    labels = np.fromfile(f"{data}/labels.u8", np.uint8).reshape(n, h, w)
    held = n // 10
    tr_x, tr_y, va_x, va_y = images[held:], labels[held:], images[:held], labels[:held]
    freq = np.bincount(tr_y.ravel(), minlength=CLASSES) / tr_y.size
    weights = jnp.asarray(np.clip(np.sqrt(freq[0] / np.maximum(freq, 1e-6)), 1, 8), jnp.float32)
    print(f"{len(tr_x)} training, {held} held-out views; pixel shares {freq.round(4)}; weights {weights}")
    params = init(jax.random.PRNGKey(0))
    state = (jax.tree_util.tree_map(jnp.zeros_like, params), jax.tree_util.tree_map(jnp.zeros_like, params))
    rng = np.random.default_rng(0)
    batch, t = 16, 0
    steps = epochs * (len(tr_x) // batch)
    start = time.time()
    for epoch in range(epochs):
        order = rng.permutation(len(tr_x))
        losses = []
        for i in range(0, len(order) - batch + 1, batch):
            idx = order[i:i + batch]
            x, y = augment(rng, tr_x[idx], tr_y[idx])
            t += 1
            lr = 3e-3 * 0.5 * (1 + np.cos(np.pi * t / steps))
            params, state, loss = step(params, state, normalise(x), jnp.asarray(y, jnp.int32), weights, lr, t)
            losses.append(float(loss))
        pred = np.concatenate([np.asarray(predict(params, normalise(va_x[i:i + 32]))) for i in range(0, held, 32)])
        door, robot = iou(pred, va_y)
        print(f"epoch {epoch + 1}: loss {np.mean(losses):.4f}, held-out IoU door {door:.3f} robot {robot:.3f}"
              f" ({time.time() - start:.0f} s)", flush=True)
    model = export(params, out)
    # The file against the JAX forward on held-out views.
    from onnx.reference import ReferenceEvaluator
    ref = ReferenceEvaluator(model)
    x = normalise(va_x[:2])
    for i in range(2):
        got = ref.run(None, {"image": x[i:i + 1]})[0]
        want = np.asarray(forward(params, x[i:i + 1], full=True))
        print(f"ONNX reference vs JAX, view {i}: max |difference| {np.abs(got - want).max():.2e}")
        assert np.abs(got - want).max() < 1e-3
    print(f"wrote {out} ({len(open(out, 'rb').read())} bytes)")


if __name__ == "__main__":
    main()
