"""The exploration loop behind docs/egofix.md's second ablation table (not part of the package).

A faster stand-in for the harness's corrector stage: the features of every (fold, split,
variant) are computed once (through ``EgoFix.features`` for the version-1 groups, here for the
candidates), then an MLP of the same shape trains on the detection rows that have missing
points, in batches of rows, and is selected by the VAL split's missing-point error.  The test
split is never read.  Results are appended to ``$EXPLORE_OUT/results.jsonl``.

    python docs/egofix/explore.py --tag NAME [--folds hotel,zara1,zara2] [--seeds 1,2]
        [--set extra=anchor+dhead mirror=1 epochs=12 bs=96 sched=step:9:0.1 lr=3e-3]

``extra`` groups: vel (per-step displacement), time (steps since the previous / to the next
observed point, track age, first / last / count), anchor (the ``motion`` group), rate (range
and bearing rates), egovel (the ego's per-step displacement), dhead (``det_heading``), obsvel
(displacement between consecutive observed points), shape (the ``shape`` group), ctx (range and
bearing of the last observed point, the ego's speed).  ``$T2FPV_DATASET`` is the built dataset.
"""

import argparse
import hashlib
import json
import math
import os
import time

import numpy as np
import torch
from torch import nn

from t2fpv_bench.correctors.egofix import SCALE, EgoFix, _rotate
from t2fpv_bench.dataset import Dataset
from t2fpv_bench.imputers.linear import linear_fill
from t2fpv_bench.nn import MLP

torch.set_num_threads(1)
OUT = os.environ.get("EXPLORE_OUT", "explore")
CACHE = os.path.join(OUT, "cache")
_DS = {}


def load(fold, split):
    if "ds" not in _DS:
        _DS["ds"] = Dataset.open(os.environ["T2FPV_DATASET"])
    tb = _DS["ds"].split(fold, split).training_batch()
    hist = linear_fill(tb)
    t = tb.to_torch()
    return t, torch.as_tensor(hist, dtype=torch.float32)


def wrap(a):
    return torch.atan2(torch.sin(a), torch.cos(a))


def build(t, hist, o):
    """features [A,F], origin, rot, plus masks."""
    base = EgoFix(inputs=o["inputs"])
    feats, origin, rot = base.features(t, hist)
    valid = t.valid.bool()
    A = valid.shape[0]
    start = t.scene_start.long()
    counts = start[1:] - start[:-1]
    ego_row = torch.repeat_interleave(start[:-1], counts)
    ego_hist = hist[ego_row]
    ego_head = torch.nan_to_num(t.heading.float()[ego_row])
    local = _rotate(hist - origin[:, None], rot, inverse=True)  # metres
    steps = torch.arange(8)
    first = valid.int().argmax(1)
    last = 7 - valid.flip(1).int().argmax(1)
    cnt = valid.sum(1)
    extra = []
    ex = set(o["extra"].split("+")) if o["extra"] else set()
    if "vel" in ex:  # per-step displacement of the imputed points in the frame (m/step)
        dv = torch.diff(local, dim=1, prepend=local[:, :1])
        extra.append(dv.flatten(1))
    if "time" in ex:  # steps from first / to last observed, count, signed gap to nearest obs
        prev = torch.where(valid, steps, torch.full_like(valid, -100, dtype=torch.long))
        prev = torch.cummax(prev, 1).values
        nxt = torch.where(valid, steps, torch.full_like(valid, 100, dtype=torch.long))
        nxt = torch.flip(torch.cummin(torch.flip(nxt, [1]), 1).values, [1])
        since_prev = (steps - prev).clamp(max=8).float() / 8
        to_next = (nxt - steps).clamp(max=8).float() / 8
        age = (steps[None] - first[:, None]).float() / 8  # steps since the track's first point
        extra += [since_prev, to_next, age, torch.stack([first / 8, last / 8, cnt / 8], -1).float()]
    if "anchor" in ex:  # velocity of the first two / last two observed points, in the frame
        order = torch.argsort((~valid).int(), dim=1, stable=True)
        r = torch.arange(A)
        f0, f1 = order[:, 0], order[:, 1]
        l0, l1 = order[r, cnt - 1], order[r, cnt - 2]
        vf_ = (local[r, f1] - local[r, f0]) / (f1 - f0).clamp(min=1)[:, None]
        vl_ = (local[r, l0] - local[r, l1]) / (l0 - l1).clamp(min=1)[:, None]
        extra += [vf_, vl_, local[r, f0] / SCALE, local[r, l0] / SCALE]
    if "rate" in ex:  # range and bearing rates from the camera at each step
        d = hist - ego_hist
        rng = d.norm(dim=-1)
        bear = torch.atan2(d[..., 1], d[..., 0]) - ego_head
        extra += [
            torch.diff(rng, dim=1, prepend=rng[:, :1]),
            wrap(torch.diff(bear, dim=1, prepend=bear[:, :1])),
        ]
    if "egovel" in ex:
        el = _rotate(ego_hist - origin[:, None], rot, inverse=True)
        extra.append(torch.diff(el, dim=1, prepend=el[:, :1]).flatten(1))
    if "dhead" in ex:  # the detector's heading of the row, relative to the frame (0 where missing)
        dh = t.heading.float()
        rel = dh - torch.atan2(rot[:, 1], rot[:, 0])[:, None]
        extra += [torch.where(valid, torch.cos(rel), 0.0), torch.where(valid, torch.sin(rel), 0.0)]
    if "obsvel" in ex:  # displacement between consecutive observed points only (0 elsewhere)
        both = valid[:, 1:] & valid[:, :-1]
        dv = torch.diff(local, dim=1) * both[..., None]
        extra.append(torch.cat([torch.zeros_like(dv[:, :1]), dv], 1).flatten(1))
    if "shape" in ex:  # the row's points relative to its last observed point, metres
        r = torch.arange(A)
        l0 = last
        extra.append((local - local[r, l0][:, None]).flatten(1))
    if "ctx" in ex:  # the row's last observed point's range and bearing, ego speed
        r = torch.arange(A)
        d = (hist - ego_hist)[r, last]
        b = torch.atan2(d[:, 1], d[:, 0]) - ego_head[r, last]
        el = _rotate(ego_hist - origin[:, None], rot, inverse=True)
        sp = (el[:, -1] - el[:, 0]).norm(dim=-1) / 7
        extra.append(torch.stack([d.norm(dim=-1) / SCALE, torch.cos(b), torch.sin(b), sp], -1))
    if extra:
        feats = torch.cat([feats] + [e.flatten(1) if e.dim() > 2 else e for e in extra], 1)
    return torch.nan_to_num(feats), origin, rot


class Net(nn.Module):
    def __init__(self, fin, h, depth, ln=True):
        super().__init__()
        self.net = MLP([fin] + [h] * depth + [16], layer_norm=ln)

    def forward(self, x):
        return self.net(x).view(-1, 8, 2)


def prep(fold, split, o):
    key = hashlib.md5(json.dumps([fold, split, o["inputs"], o["extra"]]).encode()).hexdigest()[:12]
    os.makedirs(CACHE, exist_ok=True)
    p = f"{CACHE}/{key}.pt"
    if os.path.exists(p):
        return torch.load(p)
    t, hist = load(fold, split)
    feats, origin, rot = build(t, hist, o)
    det = ~t.is_ego.bool()
    keep = det & (~t.valid.bool()).any(1)
    gl = _rotate(t.gt_hist.float() - origin[:, None], rot, inverse=True)
    hl = _rotate(hist - origin[:, None], rot, inverse=True)
    d = dict(feats=feats[keep], hl=hl[keep], gl=gl[keep], valid=t.valid.bool()[keep])
    torch.save(d, p)
    return d


def signs(o):
    """per-column sign of the features under the reflection y -> -y of the ego frame."""
    g = {"track": 6, "track+ego": 10, "track+geometry": 9, "track+ego+geometry": 13}[o["inputs"]]
    neg = {
        "track": [1],
        "track+ego": [1, 7, 9],
        "track+geometry": [1, 8],
        "track+ego+geometry": [1, 7, 9, 12],
    }[o["inputs"]]
    s = torch.ones(8, g)
    s[:, neg] = -1
    out = [s.flatten()]
    ex = o["extra"].split("+") if o["extra"] else []
    alt = torch.tensor([1.0, -1.0]).repeat(8)
    order = ["vel", "time", "anchor", "rate", "egovel", "dhead", "obsvel", "shape", "ctx"]
    for e in order:
        if e not in ex:
            continue
        if e in ("vel", "egovel", "obsvel", "shape"):
            out.append(alt)
        elif e == "ctx":
            out.append(torch.tensor([1.0, 1.0, -1.0, 1.0]))
        elif e == "time":
            out.append(torch.ones(27))
        elif e == "anchor":
            out.append(torch.tensor([1.0, -1.0]).repeat(4))
        elif e == "rate":
            out.append(torch.cat([torch.ones(8), -torch.ones(8)]))
        elif e == "dhead":
            out.append(torch.cat([torch.ones(8), -torch.ones(8)]))
    return torch.cat(out)


def run(fold, o, seed, verbose=False):
    tr, va = prep(fold, "train", o), prep(fold, "val", o)
    torch.manual_seed(seed)
    X, Xv = tr["feats"], va["feats"]
    if o["norm"] == "z":
        mu, sd = X.mean(0), X.std(0).clamp(min=1e-3)
        X, Xv = (X - mu) / sd, (Xv - mu) / sd
    net = Net(X.shape[1], o["h"], o["depth"])
    sg = signs(o)
    assert sg.numel() == X.shape[1], (sg.numel(), X.shape[1])
    nparam = sum(p.numel() for p in net.parameters())
    opt = (
        torch.optim.AdamW(net.parameters(), lr=o["lr"], weight_decay=o["wd"])
        if o["wd"]
        else torch.optim.Adam(net.parameters(), lr=o["lr"])
    )
    n = X.shape[0]
    B = o["bs"]
    steps_per = math.ceil(n / B)
    total = steps_per * o["epochs"]
    miss, missv = ~tr["valid"], ~va["valid"]

    def predict(x, hl):
        return hl / SCALE + net(x)  # residual, frame units

    def lossf(pred, g, m):
        diff = (pred - g / SCALE) * SCALE
        dist = torch.sqrt(diff.pow(2).sum(-1) + 1e-9)
        if o["loss"] == "l2":
            e = dist
        elif o["loss"] == "mse":
            e = diff.pow(2).sum(-1)
        elif o["loss"] == "huber":
            dl = o.get("delta", 1.0)
            e = torch.where(dist < dl, 0.5 * dist**2 / dl, dist - 0.5 * dl)
        w = m.float() if o["points"] == "missing" else (m.float() + o["obs_w"] * (~m).float())
        return (e * w).sum() / w.sum()

    def val_err():
        net.eval()
        with torch.no_grad():
            p = predict(Xv, va["hl"])
            dist = ((p - va["gl"] / SCALE) * SCALE).norm(dim=-1)
        net.train()
        return float(dist[missv].mean())

    base_val = float((va["hl"] - va["gl"]).norm(dim=-1)[missv].mean())
    best, best_ep, curve, step = 1e9, 0, [], 0
    t0 = time.time()
    for ep in range(o["epochs"]):
        perm = torch.randperm(n)
        for i in range(0, n, B):
            idx = perm[i : i + B]
            if o["sched"].startswith("step"):
                _, e_, f_ = o["sched"].split(":")
                lr = o["lr"] * (float(f_) if ep + 1 >= int(e_) else 1.0)
                for gq in opt.param_groups:
                    gq["lr"] = lr
            if o["sched"] == "cos":
                lr = o["lr"] * 0.5 * (1 + math.cos(math.pi * step / total))
                for gq in opt.param_groups:
                    gq["lr"] = lr
            x, hl, g, m = X[idx], tr["hl"][idx], tr["gl"][idx], miss[idx]
            if o["mirror"]:
                flip = torch.rand(len(idx)) < 0.5
                x = torch.where(flip[:, None], x * sg, x)
                fy = torch.tensor([1.0, -1.0])
                hl = torch.where(flip[:, None, None], hl * fy, hl)
                g = torch.where(flip[:, None, None], g * fy, g)
            loss = lossf(predict(x, hl), g, m)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
            opt.step()
            step += 1
        v = val_err()
        curve.append(round(v, 4))
        if v < best:
            best, best_ep = v, ep + 1
    return dict(
        fold=fold,
        seed=seed,
        base=base_val,
        best=best,
        rel=best / base_val - 1,
        best_ep=best_ep,
        curve=curve,
        nparam=nparam,
        time=time.time() - t0,
        n=n,
    )


DEFAULT = dict(
    inputs="track+ego+geometry",
    extra="",
    norm="none",
    h=128,
    depth=2,
    lr=1e-3,
    wd=0.0,
    bs=128,
    epochs=30,
    sched="const",
    loss="l2",
    points="missing",
    obs_w=0.0,
    mirror=False,
    delta=1.0,
)

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--tag", required=True)
    ap.add_argument("--folds", default="hotel,zara1,zara2")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--set", nargs="*", default=[])
    a = ap.parse_args()
    o = dict(DEFAULT)
    for kv in a.set:
        k, v = kv.split("=", 1)
        o[k] = type(DEFAULT[k])(v) if not isinstance(DEFAULT[k], bool) else v in ("1", "true")
    res = []
    for s in map(int, a.seeds.split(",")):
        for f in a.folds.split(","):
            r = run(f, o, s)
            res.append(r)
            print(
                f"{a.tag} {f} s{s}: base {r['base']:.4f} best {r['best']:.4f} "
                f"({100 * r['rel']:+.1f} %) ep {r['best_ep']} params {r['nparam']} "
                f"{r['time']:.0f}s",
                flush=True,
            )
    rels = {}
    for r in res:
        rels.setdefault(r["fold"], []).append(r["rel"])
    summ = {f: float(np.mean(v)) for f, v in rels.items()}
    print(
        f"SUMMARY {a.tag}: "
        + " ".join(f"{f} {100 * v:+.2f}" for f, v in summ.items())
        + f" | mean {100 * np.mean(list(summ.values())):+.2f}",
        flush=True,
    )
    with open(os.path.join(OUT, "results.jsonl"), "a") as fh:
        fh.write(json.dumps(dict(tag=a.tag, opts=o, res=res, summary=summ)) + "\n")
