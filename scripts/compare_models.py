"""Compare sequence-to-sequence angle refiners (paper Section V-B, Fig. 8) + a SmoothNet baseline.

    python scripts/compare_models.py                      # all models, 150 s training each (~35 min)
    python scripts/compare_models.py --seconds 20 --models TCN GRU --test-windows 500   # smoke
    python scripts/compare_models.py --smoothnet-out jarfix/weights   # also (re)write smoothnet.pt

Every model (jarfix.research.baselines.smoothnet) gets the same input (median-centred angle window + observed flag),
the same synthetic training stream (synth.generate, mixture config, window 100, numpy seed --seed:
batch k is identical for every model), the same torch seed for initialisation, the same optimiser
and schedule as scripts/train.py (AdamW, peak lr 3e-3, 2 % warm-up + cosine, grad clip 1, MSE loss)
and the same **wall-clock training budget** (--seconds, batch 128; the schedule follows the elapsed
share of the budget, so slower models take fewer steps — the steps are reported).  Results go to a
JSON file after each model (--results), so an interrupted run resumes with the models not done.
Figures: MSE in degrees² against the clean / reference angles, all frames.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np
import torch

from jarfix.refine import model as jm
from jarfix.research.baselines import smoothnet as B
from jarfix.research.training import evaluation as T  # metrics, real-data tracks, refinement helpers
from jarfix.research.training import synth

ROOT = Path(__file__).resolve().parents[1]


def train_model(model, seconds, batch, seed, lr, window=100, max_steps=10**9):
    rng = np.random.default_rng(seed)
    ranges = synth.load_ranges()
    scfg = synth.SynthConfig(window=window)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    model.train()
    t0, step, loss = time.time(), 0, torch.tensor(float("nan"))
    while True:
        frac = max((time.time() - t0) / seconds, step / max_steps)
        if frac >= 1:
            break
        for g in opt.param_groups:
            g["lr"] = lr * min(1.0, frac / 0.02) * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * frac)))
        x, o, c = synth.generate(rng, batch, scfg, ranges)
        x, o, c = (torch.from_numpy(a.astype(np.float32)) for a in (x, o, c))
        loss = torch.mean((model(x, o) - c) ** 2)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        step += 1
    model.eval()
    return {
        "steps": step,
        "train_windows": step * batch,
        "train_seconds": round(time.time() - t0, 1),
        "last_train_mse_deg2": loss.item() * T.RAD2,
    }


class _Sets:
    """Test data shared by all models (built once)."""

    def __init__(self, seed, n_test, real=True, stride=25):
        ranges = synth.load_ranges()
        self.syn = {
            label: synth.generate(seed + 1, n_test, cfg, ranges)
            for label, cfg in (("paper", synth.SynthConfig.paper()), ("mixture", synth.SynthConfig()))
        }
        xv, _, cv = synth.generate(seed + 2, 5000, synth.SynthConfig(), ranges)
        self.sg, _ = T.pick_savgol(xv, cv)
        self.real, self.stride = {}, stride
        if real:
            for kind, label in (("penn", "penn_action"), ("dense", "bonn_dense")):
                try:
                    tracks = [a for a, o in T.real_angle_tracks(kind) if o.all()]
                except Exception as exc:  # data absent
                    print(f"real data {kind}: skipped ({exc})", flush=True)
                    continue
                if not tracks:
                    continue
                r = np.random.default_rng(seed + 3)
                noisy = [synth.corrupt(r, a[None], synth.SynthConfig())[0] for a in tracks]
                self.real[label] = (tracks, noisy)

    def baselines(self):
        out = {}
        for label, (x, _, c) in self.syn.items():
            out[label] = {"noisy": T.mse_deg2(x, c), "savgol": T.mse_deg2(T.savgol(x, *self.sg), c)}
        for label, (ref, noisy) in self.real.items():
            sgs = [T.savgol(n, T.odd_at_most(self.sg[0], len(n)), self.sg[1]) for n in noisy]
            out[label] = {
                "noisy": T.mse_deg2(np.concatenate(noisy), np.concatenate(ref)),
                "savgol": T.mse_deg2(np.concatenate(sgs), np.concatenate(ref)),
                "tracks": len(ref),
                "frames": int(sum(map(len, ref))),
            }
        out["savgol_params"] = list(map(int, self.sg))
        return out

    def evaluate(self, model, smoothnet=False):
        out = {}
        t0 = time.time()
        for label, (x, o, c) in self.syn.items():
            y = B.smoothnet_refine_angles(x, o, model=model) if smoothnet else T.predict_windows(model, x, o, batch=512)
            out[label] = T.mse_deg2(y, c)
        for label, (ref, noisy) in self.real.items():
            try:
                if smoothnet:
                    ys = _by_length(lambda a: B.smoothnet_refine_angles(a, model=model), noisy)
                else:
                    ys = T.refine_by_length(model, noisy, None, self.stride, "cpu")
                out[label] = T.mse_deg2(np.concatenate(ys), np.concatenate(ref))
            except Exception as exc:  # jarfix.refine.windows unavailable / changed
                out[label] = None
                out[f"{label}_error"] = repr(exc)
        out["eval_seconds"] = round(time.time() - t0, 1)
        return out


def _by_length(fn, seqs):
    out = [None] * len(seqs)
    lengths = np.array([len(a) for a in seqs])
    for L in np.unique(lengths):
        idx = np.flatnonzero(lengths == L)
        r = fn(np.stack([seqs[i] for i in idx]))
        for j, i in enumerate(idx):
            out[i] = r[j]
    return out


def table(res):
    cols = ["paper", "mixture", "penn_action", "bonn_dense"]
    base = res["baselines"]
    lines = [
        "| model | parameters | train steps (windows) | paper-only synthetic | mixture synthetic | "
        "Penn Action real + injected | Bonn PoseTrack dense real + injected |",
        "|---|---|---|---|---|---|---|",
    ]
    f = lambda v: "–" if v is None else f"{v:.2f}"  # noqa: E731
    for name in ("noisy", "savgol"):
        label = "noisy input" if name == "noisy" else f"Savitzky-Golay {tuple(base['savgol_params'])}"
        lines.append(f"| {label} | – | – | " + " | ".join(f(base.get(c, {}).get(name)) for c in cols) + " |")
    for name, r in res["models"].items():
        lines.append(
            f"| {name} | {r['parameters']:,} | {r['train']['steps']:,} ({r['train']['train_windows']:,}) | "
            + " | ".join(f(r["test"].get(c)) for c in cols)
            + " |"
        )
    if "shipped" in res:
        r = res["shipped"]
        lines.append(
            f"| shipped refiner.pt (BiGRU-Attention, scripts/train.py) | {r['parameters']:,} | "
            f"{r['steps']:,} | " + " | ".join(f(r["test"].get(c)) for c in cols) + " |"
        )
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", nargs="*", default=list(B.ARCHITECTURES) + ["SmoothNet"])
    ap.add_argument("--seconds", type=float, default=150.0, help="training wall time per model")
    ap.add_argument(
        "--steps",
        type=int,
        default=None,
        help="train every model for this many steps instead (equal steps, not equal time)",
    )
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--test-windows", type=int, default=5000)
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--results", default="/tmp/jarfix_compare_models.json")
    ap.add_argument("--smoothnet-out", default=None, help="folder to write smoothnet.pt + card into")
    ap.add_argument("--no-shipped", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    seconds, max_steps = (math.inf, args.steps) if args.steps else (args.seconds, 10**9)
    path = Path(args.results)
    res = json.loads(path.read_text()) if path.is_file() else {}
    res.setdefault("models", {})
    res["setup"] = {
        "budget": f"same number of steps ({args.steps})" if args.steps else "same wall time per model",
        "seconds": None if args.steps else args.seconds,
        "steps": args.steps,
        "batch": args.batch,
        "seed": args.seed,
        "lr": args.lr,
        "test_windows": args.test_windows,
        "cpu": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "real_stride": 25,
    }
    sets = _Sets(args.seed, args.test_windows, real=not args.no_real)
    res["baselines"] = sets.baselines()
    print(json.dumps(res["baselines"]), flush=True)
    if not args.no_shipped and "shipped" not in res:
        m = jm.load_default()
        res["shipped"] = {
            "parameters": B.n_params(m),
            "steps": jm.model_card()["training"]["steps"],
            "test": sets.evaluate(m),
        }
    for name in args.models:
        if name in res["models"]:
            print(f"{name}: done already", flush=True)
            continue
        torch.manual_seed(args.seed)
        if name == "SmoothNet":
            model = B.SmoothNet()
            tr = train_model(
                model, seconds, args.batch, args.seed, args.lr, window=model.config.window, max_steps=max_steps
            )
            test = sets.evaluate(model, smoothnet=True)
            if args.smoothnet_out:
                out = Path(args.smoothnet_out)
                B.save_smoothnet(model, out / B.SMOOTHNET_FILE)
                card = {
                    "model": (
                        "SmoothNet architecture (Zeng et al. 2022) per angle sequence, "
                        "jarfix.research.baselines.smoothnet.SmoothNet"
                    ),
                    "config": model.config.__dict__,
                    "parameters": B.n_params(model),
                    "published_structure": (
                        "window 32, hidden 512, residual hidden 512, 3 blocks, dropout 0.5; here smaller (config)"
                    ),
                    "input": (
                        "32-frame window of angles (radians), median of observed samples subtracted; no observed flag"
                    ),
                    "synthetic_data": {**synth.SynthConfig(window=model.config.window).__dict__},
                    "training": {
                        **tr,
                        "seed": args.seed,
                        "batch": args.batch,
                        "optimizer": (
                            f"AdamW peak lr {args.lr}, warm-up + cosine over {args.seconds:.0f} s, "
                            "grad clip 1.0, MSE (rad²)"
                        ),
                        "cpu": res["setup"]["cpu"],
                        "threads": torch.get_num_threads(),
                        "torch": torch.__version__,
                    },
                    "test_mse_deg2": test,
                    "test_note": "scripts/compare_models.py test sets; whole windows/tracks refined "
                    "with smoothnet_refine_angles (windows 32, stride 16, averaged)",
                    "baselines_mse_deg2": res["baselines"],
                }
                (out / B.SMOOTHNET_CARD).write_text(json.dumps(card, indent=1) + "\n")
        else:
            model = B.build(name)
            tr = train_model(model, seconds, args.batch, args.seed, args.lr, max_steps=max_steps)
            test = sets.evaluate(model)
        res["models"][name] = {"parameters": B.n_params(model), "train": tr, "test": test}
        print(name, json.dumps(res["models"][name]), flush=True)
        path.write_text(json.dumps(res, indent=1) + "\n")
    path.write_text(json.dumps(res, indent=1) + "\n")
    print(table(res))


if __name__ == "__main__":
    main()
