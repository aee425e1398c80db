#!/usr/bin/env python3
"""Train pipescout's defect detector from scratch on CPU and export it to ONNX.

A small single-stage YOLO-style detector of the project's own (PyTorch + torchvision only,
both BSD): a strided conv backbone, a two-level feature pyramid (strides 8 and 16), one
anchor per cell and level, YOLOv5's box decoding done inside the graph so the ONNX output is
YOLOv5's layout, 1 x N x (5 + C): cx, cy, w, h (input pixels), objectness, class scores.

Data: `pipescout synth --defect-images N` sets (images/, labels/ in YOLO format). Training
and validation sets come from different seeds, so validation images are pipes, looks and
defects the model never saw.

    pipescout synth --profile profiles/pipe1-600mm-90m.toml --defect-images 3000 --seed 1 --out DATA/train
    pipescout synth --profile profiles/pipe1-600mm-90m.toml --defect-images 500 --seed 2 --out DATA/val
    nice -n 10 python3 scripts/train_defects.py --train DATA/train --val DATA/val --out models/defects

writes models/defects.onnx (opset 12, static 1x3x256x320 input), models/defects-v8.onnx
(the same network with a YOLOv8-layout head, 1 x (4 + C) x N, for the loader's tests) and
models/defects.metrics.json (mAP@0.5 per class on the validation set, the command, seeds).
The class table models/defects.classes.toml is data kept by hand beside the model.
"""

import argparse
import json
import math
import os
import random
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import torchvision
from PIL import Image

IN_W, IN_H = 320, 256  # network input; 320x240 frames are letterboxed with 8 px bands
STRIDES = (8, 16)
ANCHORS = ((20.0, 20.0), (64.0, 64.0))  # one per level, input pixels (square: see decode)
PAD_VALUE = 114


def conv(c_in, c_out, k=3, s=1):
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, k, s, k // 2, bias=False),
        nn.BatchNorm2d(c_out),
        nn.SiLU(),
    )


class Block(nn.Module):
    """A residual pair of convs (1x1 then 3x3)."""

    def __init__(self, c):
        super().__init__()
        self.a = conv(c, c // 2, 1)
        self.b = conv(c // 2, c, 3)

    def forward(self, x):
        return x + self.b(self.a(x))


class Detector(nn.Module):
    def __init__(self, num_classes, layout="v5"):
        super().__init__()
        self.nc = num_classes
        self.layout = layout
        self.stem = nn.Sequential(conv(3, 16, 3, 2), conv(16, 32, 3, 2), Block(32))
        self.c3 = nn.Sequential(conv(32, 64, 3, 2), Block(64), Block(64))  # stride 8
        self.c4 = nn.Sequential(conv(64, 96, 3, 2), Block(96))  # stride 16
        self.c5 = nn.Sequential(conv(96, 128, 3, 2), Block(128))  # stride 32
        self.lat5 = conv(128, 96, 1)
        self.p4 = nn.Sequential(conv(192, 96, 1), conv(96, 96, 3))
        self.lat4 = conv(96, 64, 1)
        self.p3 = nn.Sequential(conv(128, 64, 1), conv(64, 64, 3))
        self.head3 = nn.Conv2d(64, 5 + num_classes, 1)
        self.head4 = nn.Conv2d(96, 5 + num_classes, 1)
        self.up = nn.Upsample(scale_factor=2, mode="nearest")
        for h in (self.head3, self.head4):
            # Start with low objectness and class scores (the YOLO prior): most cells are empty.
            with torch.no_grad():
                h.bias[4] = -4.5
                h.bias[5:] = -3.0
        grids = []
        for s in STRIDES:
            gh, gw = IN_H // s, IN_W // s
            yv, xv = torch.meshgrid(torch.arange(gh), torch.arange(gw), indexing="ij")
            grids.append(torch.stack((xv, yv), -1).reshape(1, gh * gw, 2).float())
        self.register_buffer("grid3", grids[0])
        self.register_buffer("grid4", grids[1])

    def raw(self, x):
        """Head outputs per level, (B, H*W, 5 + C), before any activation."""
        x3 = self.c3(self.stem(x))
        x4 = self.c4(x3)
        x5 = self.c5(x4)
        p4 = self.p4(torch.cat((self.up(self.lat5(x5)), x4), 1))
        p3 = self.p3(torch.cat((self.up(self.lat4(p4)), x3), 1))
        outs = []
        for h, f in ((self.head3, p3), (self.head4, p4)):
            o = h(f)
            b, c, gh, gw = o.shape
            outs.append(o.reshape(b, c, gh * gw).permute(0, 2, 1))
        return outs

    def decode(self, raws):
        """YOLOv5 decoding: xy = (2s - 0.5 + grid) * stride, wh = (2s)^2 * anchor."""
        dets = []
        for o, grid, s, a in zip(raws, (self.grid3, self.grid4), STRIDES, ANCHORS):
            y = torch.sigmoid(o)
            xy = (y[..., 0:2] * 2.0 - 0.5 + grid) * s
            wh2 = y[..., 2:4] * 2.0
            # Anchors are square, so a scalar: OpenCV 4.6 cannot broadcast a [2] constant
            # over [1, N, 2] (its Eltwise asserts in shape_utils total()).
            wh = wh2 * wh2 * a[0]
            dets.append(torch.cat((xy, wh, y[..., 4:]), -1))
        return torch.cat(dets, 1)

    def forward(self, x):
        d = self.decode(self.raw(x))
        if self.layout == "v8":
            # YOLOv8/11 layout: no objectness, class scores = obj * cls, (B, 4 + C, N).
            scores = d[..., 5:] * d[..., 4:5]
            return torch.cat((d[..., 0:4], scores), -1).permute(0, 2, 1)
        return d


def load_set(root):
    names = sorted(f for f in os.listdir(os.path.join(root, "images")) if f.endswith(".jpg"))
    imgs, labels = [], []
    for n in names:
        im = np.asarray(Image.open(os.path.join(root, "images", n)).convert("RGB"))
        h, w = im.shape[:2]
        if (w, h) != (IN_W, IN_H - 16):
            sys.exit(f"{root}/images/{n}: {w}x{h}, expected 320x240")
        imgs.append(im)
        rows = []
        lp = os.path.join(root, "labels", n[:-4] + ".txt")
        with open(lp) as f:
            for ln, line in enumerate(f, 1):
                parts = line.split()
                if not parts:
                    continue
                if len(parts) != 5:
                    sys.exit(f"{lp}:{ln}: expected 'class cx cy w h', found {line!r}")
                c, cx, cy, bw, bh = int(parts[0]), *map(float, parts[1:])
                # To input pixels (letterbox: same width, 8 px band above).
                rows.append([c, cx * w, cy * h + 8, bw * w, bh * h])
        labels.append(np.array(rows, dtype=np.float32).reshape(-1, 5))
    return np.stack(imgs), labels


def letterbox_batch(imgs):
    """uint8 (B, 240, 320, 3) -> float (B, 3, 256, 320) in 0..1 with grey bands."""
    b = imgs.shape[0]
    out = np.full((b, IN_H, IN_W, 3), PAD_VALUE, dtype=np.uint8)
    out[:, 8 : 8 + imgs.shape[1]] = imgs
    return torch.from_numpy(out).permute(0, 3, 1, 2).float() / 255.0


def augment(imgs, labels, rng):
    imgs = imgs.copy()
    labels = [l.copy() for l in labels]
    for i in range(len(imgs)):
        if rng.random() < 0.5:
            imgs[i] = imgs[i][:, ::-1]
            labels[i][:, 1] = IN_W - labels[i][:, 1]
        gain = rng.uniform(0.6, 1.4)
        tint = np.array([rng.uniform(0.85, 1.15) for _ in range(3)], dtype=np.float32)
        imgs[i] = np.clip(imgs[i].astype(np.float32) * gain * tint, 0, 255).astype(np.uint8)
    return imgs, labels


def giou(a, b):
    """GIoU of boxes (N, 4) cx, cy, w, h."""
    a1, a2 = a[:, :2] - a[:, 2:] / 2, a[:, :2] + a[:, 2:] / 2
    b1, b2 = b[:, :2] - b[:, 2:] / 2, b[:, :2] + b[:, 2:] / 2
    inter = (torch.min(a2, b2) - torch.max(a1, b1)).clamp(min=0).prod(1)
    union = a[:, 2:].prod(1) + b[:, 2:].prod(1) - inter + 1e-7
    iou = inter / union
    hull = (torch.max(a2, b2) - torch.min(a1, b1)).clamp(min=0).prod(1) + 1e-7
    return iou - (hull - union) / hull, iou


def build_targets(labels, level):
    """Positive cells for one level: (batch idx, cell idx, class, box cx cy w h)."""
    s = STRIDES[level]
    aw, ah = ANCHORS[level]
    gw, gh = IN_W // s, IN_H // s
    out = []
    for bi, lab in enumerate(labels):
        for c, cx, cy, w, h in lab:
            r = max(w / aw, aw / max(w, 1e-3), h / ah, ah / max(h, 1e-3))
            if r > 4.0:
                continue
            gx, gy = cx / s, cy / s
            gi, gj = int(gx), int(gy)
            cells = {(gi, gj)}
            # YOLOv5: also the two neighbours nearest the centre.
            cells.add((gi - 1, gj) if gx - gi < 0.5 else (gi + 1, gj))
            cells.add((gi, gj - 1) if gy - gj < 0.5 else (gi, gj + 1))
            for i, j in cells:
                if 0 <= i < gw and 0 <= j < gh:
                    out.append((bi, j * gw + i, int(c), cx, cy, w, h))
    return out


def loss_fn(model, raws, labels):
    nc = model.nc
    lbox = torch.zeros(())
    lobj = torch.zeros(())
    lcls = torch.zeros(())
    npos = 0
    balance = (4.0, 1.0)
    for level, (o, grid) in enumerate(zip(raws, (model.grid3, model.grid4))):
        s, a = STRIDES[level], ANCHORS[level]
        tobj = torch.zeros(o.shape[:2])
        t = build_targets(labels, level)
        if t:
            tt = torch.tensor(t, dtype=torch.float32)
            bi, ci, cls = tt[:, 0].long(), tt[:, 1].long(), tt[:, 2].long()
            p = o[bi, ci]
            y = torch.sigmoid(p)
            xy = (y[:, 0:2] * 2.0 - 0.5 + grid[0, ci]) * s
            wh = (y[:, 2:4] * 2.0) ** 2 * torch.tensor(a)
            g, iou = giou(torch.cat((xy, wh), 1), tt[:, 3:7])
            lbox = lbox + (1.0 - g).sum()
            tobj[bi, ci] = iou.detach().clamp(0)
            tc = F.one_hot(cls, nc).float()
            lcls = lcls + F.binary_cross_entropy_with_logits(p[:, 5:], tc, reduction="sum") / nc
            npos += len(t)
        lobj = lobj + balance[level] * F.binary_cross_entropy_with_logits(o[..., 4], tobj)
    npos = max(npos, 1)
    return 0.05 * 20 * lbox / npos + lobj * 3.0 + 0.5 * 4 * lcls / npos


@torch.no_grad()
def predict(model, imgs, conf=0.001, iou=0.5):
    model.eval()
    results = []
    for i in range(0, len(imgs), 32):
        d = model(letterbox_batch(imgs[i : i + 32]))
        for det in d:
            scores, cls = (det[:, 5:] * det[:, 4:5]).max(1)
            keep = scores > conf
            boxes = det[keep, :4]
            xyxy = torch.cat((boxes[:, :2] - boxes[:, 2:] / 2, boxes[:, :2] + boxes[:, 2:] / 2), 1)
            k = torchvision.ops.batched_nms(xyxy, scores[keep], cls[keep], iou)[:100]
            results.append((xyxy[k], scores[keep][k], cls[keep][k]))
    return results


def average_precision(tp, conf, n_gt):
    if n_gt == 0:
        return float("nan")
    if len(tp) == 0:
        return 0.0
    order = np.argsort(-np.array(conf))
    tp = np.array(tp)[order]
    ctp, cfp = np.cumsum(tp), np.cumsum(1 - tp)
    recall = ctp / n_gt
    precision = ctp / np.maximum(ctp + cfp, 1e-9)
    # All-point interpolation (as VOC 2010+ and COCO's 101-point in the limit).
    mrec = np.concatenate(([0.0], recall, [1.0]))
    mpre = np.concatenate(([1.0], precision, [0.0]))
    mpre = np.flip(np.maximum.accumulate(np.flip(mpre)))
    idx = np.where(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1]))


def evaluate(model, imgs, labels, nc, iou_thr=0.5):
    preds = predict(model, imgs)
    per_class = {c: ([], [], 0) for c in range(nc)}
    for (boxes, scores, cls), lab in zip(preds, labels):
        gt = torch.from_numpy(lab)
        gxyxy = torch.cat((gt[:, 1:3] - gt[:, 3:5] / 2, gt[:, 1:3] + gt[:, 3:5] / 2), 1)
        for c in range(nc):
            tp, conf, n = per_class[c]
            gmask = gt[:, 0].long() == c if len(gt) else torch.zeros(0, dtype=torch.bool)
            g = gxyxy[gmask]
            used = torch.zeros(len(g), dtype=torch.bool)
            pm = cls == c
            for b, s in sorted(zip(boxes[pm], scores[pm]), key=lambda x: -float(x[1])):
                hit = 0
                if len(g):
                    ious = torchvision.ops.box_iou(b[None], g)[0]
                    ious[used] = -1
                    j = int(ious.argmax())
                    if ious[j] >= iou_thr:
                        used[j] = True
                        hit = 1
                tp.append(hit)
                conf.append(float(s))
            per_class[c] = (tp, conf, n + int(gmask.sum()))
    return {c: (average_precision(*per_class[c]), per_class[c][2]) for c in range(nc)}


def modules_in_call_order(model, x):
    """The Conv2d modules of `model` in the order a forward pass calls them."""
    order = []
    hooks = [m.register_forward_hook(lambda m, i, o: order.append(m)) for m in model.modules() if isinstance(m, nn.Conv2d)]
    model.eval()
    with torch.no_grad():
        model.raw(x)
    for h in hooks:
        h.remove()
    return order


def init_from_onnx(model, path, calib):
    """Start training from the weights of a model this script exported before.

    The export folds each BatchNorm into the conv before it, so the ONNX file holds one
    weight and bias per conv. Each conv gets its weight back; its BatchNorm is set so that
    the network computes exactly what the file does in eval mode and, in training mode,
    nearly the same: running mean and variance are the statistics of the conv's output on
    `calib` images, gamma = sqrt(var + eps) and beta = mean + folded bias undo the
    normalisation. Without that, training mode's batch statistics would rescale every
    layer at the first step and the start would be lost.
    """
    import onnx
    from onnx import numpy_helper

    graph = onnx.load(path).graph
    weights = {t.name: numpy_helper.to_array(t) for t in graph.initializer}
    onnx_convs = [n for n in graph.node if n.op_type == "Conv"]
    if any(n.op_type == "BatchNormalization" for n in graph.node):
        sys.exit(f"{path}: has BatchNormalization nodes; --init expects this script's folded export")
    x = letterbox_batch(calib[:1])
    torch_convs = modules_in_call_order(model, x)
    if len(onnx_convs) != len(torch_convs):
        sys.exit(f"{path}: {len(onnx_convs)} Conv nodes, this network has {len(torch_convs)}")
    bn_after = {}
    for m in model.modules():
        if isinstance(m, nn.Sequential) and len(m) >= 2 and isinstance(m[0], nn.Conv2d) and isinstance(m[1], nn.BatchNorm2d):
            bn_after[m[0]] = m[1]
    folded_bias = {}
    with torch.no_grad():
        for node, conv_m in zip(onnx_convs, torch_convs):
            w = weights[node.input[1]]
            if tuple(w.shape) != tuple(conv_m.weight.shape):
                sys.exit(f"{path}: Conv {node.name} weight {w.shape}, network expects {tuple(conv_m.weight.shape)}")
            b = weights[node.input[2]] if len(node.input) > 2 else np.zeros(w.shape[0], np.float32)
            conv_m.weight.copy_(torch.from_numpy(w))
            bn = bn_after.get(conv_m)
            if bn is None:
                conv_m.bias.copy_(torch.from_numpy(b))
                continue
            folded_bias[bn] = torch.from_numpy(b)
            bn.weight.fill_(1.0)
            bn.bias.copy_(folded_bias[bn])
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0 - bn.eps)
    # Statistics of each BatchNorm's input with the network as exported (eval mode).
    sums = {bn: [0.0, 0.0, 0] for bn in folded_bias}

    def record(bn, inputs, _out):
        z = inputs[0].double()
        s = sums[bn]
        s[0] = s[0] + z.sum((0, 2, 3))
        s[1] = s[1] + (z * z).sum((0, 2, 3))
        s[2] += z.shape[0] * z.shape[2] * z.shape[3]

    hooks = [bn.register_forward_hook(record) for bn in folded_bias]
    model.eval()
    with torch.no_grad():
        before = model(letterbox_batch(calib[:4]))
        for i in range(0, len(calib), 16):
            model.raw(letterbox_batch(calib[i : i + 16]))
    for h in hooks:
        h.remove()
    with torch.no_grad():
        for bn, (s1, s2, n) in sums.items():
            mean = s1 / n
            var = (s2 / n - mean * mean).clamp(min=1e-6)
            bn.running_mean.copy_(mean.float())
            bn.running_var.copy_(var.float())
            bn.weight.copy_(torch.sqrt(var + bn.eps).float())
            bn.bias.copy_(mean.float() + folded_bias[bn])
        after = model(letterbox_batch(calib[:4]))
    drift = float((after - before).abs().max())
    print(f"initialised from {path}: {len(onnx_convs)} convs, eval output moved {drift:.2e} by the BatchNorm set-up", flush=True)
    if drift > 1e-2:
        sys.exit(f"{path}: the BatchNorm set-up changed the network's output by {drift}")


def report_map(model, imgs, labels, names):
    """Print and return AP@0.5 per class and their mean on a validation set."""
    ap50 = evaluate(model, imgs, labels, len(names))
    valid = [v for v, n in ap50.values() if n > 0]
    m = float(np.mean(valid)) if valid else float("nan")
    for c, (v, n) in ap50.items():
        print(f"  {names[c]:22s} AP@0.5 {v:.3f} ({n} boxes)")
    print(f"mAP@0.5 {m:.3f}", flush=True)
    return ap50, m


def export(model, path, layout):
    model.layout = layout
    model.eval()
    x = torch.zeros(1, 3, IN_H, IN_W)
    torch.onnx.export(
        model,
        x,
        path,
        opset_version=12,
        input_names=["images"],
        output_names=["output0"],
        do_constant_folding=True,
        dynamo=False,
    )
    model.layout = "v5"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--train", required=True)
    ap.add_argument("--val", required=True)
    ap.add_argument("--out", required=True, help="path stem: writes STEM.onnx, STEM-v8.onnx")
    ap.add_argument("--epochs", type=int, default=0, help="0: as many as --budget-min allows")
    ap.add_argument("--budget-min", type=float, default=35.0)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--init", help="start from this ONNX file's weights (an earlier export of this script)")
    ap.add_argument("--eval-only", action="store_true", help="with --init: print its validation mAP, train nothing")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = random.Random(args.seed)

    with open(os.path.join(args.train, "classes.txt")) as f:
        names = [l.strip() for l in f if l.strip()]
    nc = len(names)
    t0 = time.time()
    tr_imgs, tr_labels = load_set(args.train)
    va_imgs, va_labels = load_set(args.val)
    print(f"loaded {len(tr_imgs)} train, {len(va_imgs)} val images in {time.time() - t0:.0f} s", flush=True)

    model = Detector(nc)
    n_params = sum(p.numel() for p in model.parameters())
    print(f"{n_params} parameters", flush=True)
    if args.init:
        init_from_onnx(model, args.init, tr_imgs[:256])
    if args.eval_only:
        if not args.init:
            sys.exit("--eval-only needs --init MODEL.onnx")
        report_map(model, va_imgs, va_labels, names)
        return
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=5e-4)
    steps_per_epoch = math.ceil(len(tr_imgs) / args.batch)
    epochs = args.epochs
    total = None
    step = 0
    started = time.time()
    epoch = 0
    while True:
        model.train()
        order = list(range(len(tr_imgs)))
        rng.shuffle(order)
        run_loss = 0.0
        for bi in range(steps_per_epoch):
            idx = order[bi * args.batch : (bi + 1) * args.batch]
            imgs, labels = augment(tr_imgs[idx], [tr_labels[i] for i in idx], rng)
            x = letterbox_batch(np.ascontiguousarray(imgs))
            if total is None and step == 20:
                per_step = (time.time() - started) / 20
                if epochs == 0:
                    epochs = max(1, int(args.budget_min * 60 / (per_step * steps_per_epoch)))
                total = epochs * steps_per_epoch
                print(f"{per_step:.2f} s/step: {epochs} epochs of {steps_per_epoch} steps", flush=True)
            plan = total or (max(epochs, 1) * steps_per_epoch)
            warm = min(1.0, (step + 1) / 100)
            lr = args.lr * warm * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(step / plan, 1.0))))
            for g in opt.param_groups:
                g["lr"] = lr
            loss = loss_fn(model, model.raw(x), labels)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            run_loss += float(loss)
            step += 1
        epoch += 1
        print(f"epoch {epoch}/{epochs} loss {run_loss / steps_per_epoch:.4f} ({time.time() - started:.0f} s)", flush=True)
        if epoch >= epochs:
            break

    ap50, m = report_map(model, va_imgs, va_labels, names)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    torch.save(model.state_dict(), args.out + ".pt")
    export(model, args.out + ".onnx", "v5")
    export(model, args.out + "-v8.onnx", "v8")
    with open(args.out + ".metrics.json", "w") as f:
        json.dump(
            {
                "command": " ".join(sys.argv),
                "torch": torch.__version__,
                "train_images": len(tr_imgs),
                "val_images": len(va_imgs),
                "epochs": epochs,
                "seed": args.seed,
                "parameters": n_params,
                "train_seconds": round(time.time() - started),
                "map50": m,
                "ap50": {names[c]: {"ap": v, "boxes": n} for c, (v, n) in ap50.items()},
            },
            f,
            indent=2,
        )
    print(f"wrote {args.out}.onnx, {args.out}-v8.onnx, {args.out}.metrics.json")


if __name__ == "__main__":
    main()
