"""Train the BiGRU-Attention angle refiner on synthetic windows and write weights + model card.

    python scripts/train.py                      # full run (CPU, ~35 min on 2 cores)
    python scripts/train.py --steps 200 --out /tmp/smoke   # smoke run
    python scripts/train.py --eval-only          # recompute the figures of the shipped model
    python scripts/train.py --stats              # synthetic vs real angle statistics (table)
    python scripts/train.py --noise detector --init jarfix/weights/refiner.pt --name refiner_detector \
        --lr 1e-3 --max-minutes 25             # the detector profile's refiner (fine-tuned)

Training windows are generated on the fly per batch (seeded); test/validation sets are fixed seeds.
Figures are MSE in degrees² over all frames of the windows / tracks, against the clean angles.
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
from jarfix.research.training import synth
from jarfix.research.training.evaluation import (
    RAD2,
    mse_deg2,
    odd_at_most,
    pick_savgol,
    predict_windows,
    real_angle_tracks,
    refine_by_length,
    savgol,
)

ROOT = Path(__file__).resolve().parents[1]


def _windows_of(tracks, window=100, step=50, dense_only=True):
    xs, obs = [], []
    for ang, ok in tracks:
        if len(ang) < window:
            continue
        for s in range(0, len(ang) - window + 1, step):
            o = ok[s : s + window]
            if dense_only and not o.all():
                continue
            xs.append(synth.fill_missing(ang[s : s + window][None], o[None])[0])
            obs.append(o)
    return np.array(xs), np.array(obs)


def window_stats(x, obs=None):
    """Per-window statistics in degrees: median |Δθ| per frame, 95th pct |Δθ|, range, noise level."""
    d = np.abs(np.diff(x, axis=1)) * 180 / np.pi
    rng_ = np.ptp(x, axis=1) * 180 / np.pi
    # noise level: robust std of the second difference / sqrt(6) (white noise of std s gives 6 s²)
    d2 = np.diff(x, 2, axis=1) * 180 / np.pi
    noise = 1.4826 * np.median(np.abs(d2 - np.median(d2, 1, keepdims=True)), 1) / np.sqrt(6)
    wraps = np.floor((x + np.pi) / (2 * np.pi))
    wrap = (np.abs(np.diff(wraps, axis=1)) > 0).any(1)  # crosses ±180° of the raw atan2
    return {
        "speed_med": np.median(d, 1),
        "speed_p95": np.percentile(d, 95, axis=1),
        "range": rng_,
        "noise": noise,
        "wrap": wrap.astype(float),
        "big_jump": (d > 30).any(1).astype(float),
    }


def stats_table(seed=0, n=20000):
    rows = {}
    for name in ("penn", "dense"):
        tr = real_angle_tracks(name)
        if tr:
            x, _ = _windows_of(tr, step=25)
            rows[f"real: {'Penn Action' if name == 'penn' else 'Bonn PoseTrack dense'} ({len(x)} windows)"] = (
                window_stats(x)
            )
    rng = np.random.default_rng(seed)
    ranges = synth.load_ranges()
    paper = synth.SynthConfig.paper()
    mix = synth.SynthConfig()
    for label, cfg in (("synthetic paper-only clean", paper), ("synthetic mixture clean", mix)):
        rows[label] = window_stats(synth.clean_windows(rng, n, cfg, ranges))
    x, _, _ = synth.generate(rng, n, mix, ranges)
    rows["synthetic mixture noisy"] = window_stats(x)
    lines = [
        "| windows (100 frames) | median \\|Δθ\\|/frame ° (p50 / p90) | p95 \\|Δθ\\| ° (p50 / p90) "
        "| range ° (p10 / p50 / p90) | noise σ ° (p50 / p90) | crosses ±180° | any jump > 30° |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, s in rows.items():
        p = lambda v, q: np.percentile(v, q)  # noqa: E731
        lines.append(
            f"| {label} | {p(s['speed_med'], 50):.2f} / {p(s['speed_med'], 90):.2f} | "
            f"{p(s['speed_p95'], 50):.1f} / {p(s['speed_p95'], 90):.1f} | "
            f"{p(s['range'], 10):.0f} / {p(s['range'], 50):.0f} / {p(s['range'], 90):.0f} | "
            f"{p(s['noise'], 50):.2f} / {p(s['noise'], 90):.2f} | {100 * s['wrap'].mean():.0f} % | "
            f"{100 * s['big_jump'].mean():.0f} % |"
        )
    return "\n".join(lines)


# --------------------------------------------------------------------------- evaluation


def mixture_config(noise: str = "annotation", window: int = 100) -> synth.SynthConfig:
    """The training mixture for a noise model: "annotation" (the default refiner) or "detector"."""
    return synth.SynthConfig.detector(window) if noise == "detector" else synth.SynthConfig(window=window)


def eval_synthetic(model, seed, n_test, device="cpu", noise="annotation"):
    ranges = synth.load_ranges()
    xv, ov, cv = synth.generate(seed + 2, 5000, mixture_config(noise), ranges)
    sg, _ = pick_savgol(xv, cv)
    out = {
        "savgol": {
            "window_length": sg[0],
            "polyorder": sg[1],
            "mode": "interp",
            "chosen": "lowest MSE on a 5,000-window mixture validation set (seed+2)",
        }
    }
    tests = [("paper", synth.SynthConfig.paper()), ("mixture", synth.SynthConfig())]
    if noise == "detector":
        tests.append(("detector", synth.SynthConfig.detector()))
    for label, cfg in tests:
        x, o, c = synth.generate(seed + 1, n_test, cfg, ranges)
        y = predict_windows(model, x, o, device)
        out[label] = {
            "windows": n_test,
            "noisy_mse_deg2": mse_deg2(x, c),
            "savgol_mse_deg2": mse_deg2(savgol(x, *sg), c),
            "model_mse_deg2": mse_deg2(y, c),
        }
        if label != "paper":
            m = ~o
            out[label]["unobserved_frames"] = {
                "linear_interp_mse_deg2": mse_deg2(x, c, m),
                "model_mse_deg2": mse_deg2(y, c, m),
            }
    return out


def eval_real(model, seed, sg, device="cpu", stride=10):
    """Real limb-angle tracks (reference) + injected jitter/outliers; refine whole tracks."""
    out = {}
    for kind, label in (("penn", "penn_action"), ("dense", "bonn_posetrack18_dense")):
        tracks = [(a, o) for a, o in real_angle_tracks(kind) if o.all()]
        if not tracks:
            continue
        rng = np.random.default_rng(seed + 3)
        refs, noisy = [], []
        for ang, _ in tracks:
            refs.append(ang)
            noisy.append(synth.corrupt(rng, ang[None], _real_cfg())[0])
        res = {"tracks": len(tracks), "frames": int(sum(len(a) for a in refs))}
        ref_all, noisy_all = np.concatenate(refs), np.concatenate(noisy)
        sg_all = np.concatenate([savgol(n, odd_at_most(sg[0], len(n)), sg[1]) for n in noisy])
        model_all = np.concatenate(refine_by_length(model, noisy, None, stride, device))
        res.update(
            noisy_mse_deg2=mse_deg2(noisy_all, ref_all),
            savgol_mse_deg2=mse_deg2(sg_all, ref_all),
            model_mse_deg2=mse_deg2(model_all, ref_all),
        )
        out[label] = res
    out["bonn_posetrack18_sparsified"] = eval_real_sparse(model, seed, sg, device, stride)
    return out


def eval_real_sparse(model, seed, sg, device="cpu", stride=10):
    """Dense Bonn tracks labelled PoseTrack-style (30-frame dense block in the middle, every 4th
    frame elsewhere) + injected jitter/outliers; error against the dense reference on all frames and
    on the unlabelled ones (which the model fills in, vs linear interpolation)."""
    rng = np.random.default_rng(seed + 4)
    refs, noisys, obss = [], [], []
    for ang, ok in real_angle_tracks("dense"):
        if not ok.all() or len(ang) < 40:
            continue
        t = np.arange(len(ang))
        mid = len(ang) // 2
        obs = (t % 4 == 0) | ((t >= mid - 15) & (t < mid + 15))
        noisy = synth.corrupt(rng, ang[None], _real_cfg())[0]
        noisy[~obs] = np.nan
        refs.append(ang), noisys.append(noisy), obss.append(obs)
    outs = refine_by_length(model, noisys, obss, stride, device)
    lins = [synth.fill_missing(n[None], o[None])[0] for n, o in zip(noisys, obss)]
    sgs = [savgol(lin, odd_at_most(sg[0], len(lin)), sg[1]) for lin in lins]
    masks = [~o for o in obss]
    ref, m = np.concatenate(refs), np.concatenate(masks)
    res = {"tracks": len(refs), "frames": int(len(ref)), "unlabelled_share": float(m.mean())}
    for name, arr in (("linear_interp", lins), ("savgol", sgs), ("model", outs)):
        a = np.concatenate(arr)
        res[f"{name}_mse_deg2"] = mse_deg2(a, ref)
        res[f"{name}_unlabelled_mse_deg2"] = mse_deg2(a, ref, m)
    return res


def _real_cfg():
    # the same corruption as the training windows (jitter 3σ<45° or annotation level, 5 % outliers)
    return synth.SynthConfig()


def short_track_comparison(model, seed, n=2000, lengths=(10, 20, 40, 60, 80)):
    """MSE (deg²) of refine_angles on tracks shorter than the window: shorter window vs reflection."""
    from jarfix.refine.windows import refine_angles

    ranges, out = synth.load_ranges(), {}
    for L in lengths:
        rng = np.random.default_rng(seed + 10 + L)
        cfg = synth.SynthConfig(window=L, p_missing=0.0)
        clean = synth.clean_windows(rng, n, cfg, ranges)
        noisy = synth.corrupt(rng, clean, cfg)
        out[str(L)] = {"noisy": mse_deg2(noisy, clean)}
        for mode in ("shorter", "reflect"):
            out[str(L)][mode] = mse_deg2(refine_angles(noisy, model=model, short=mode).angles, clean)
    return out


def stride_comparison(model, seed, strides=(5, 10, 25, 50), n=32, length=600):
    """MSE (deg²) and angle-frames/s of whole-track refinement for several strides (synthetic)."""
    from jarfix.refine.windows import refine_angles

    rng = np.random.default_rng(seed + 20)
    cfg = synth.SynthConfig(window=length, p_missing=0.0)
    clean = synth.clean_windows(rng, n, cfg, synth.load_ranges())
    noisy = synth.corrupt(rng, clean, cfg)
    out = {"tracks": n, "frames": length, "noisy": mse_deg2(noisy, clean)}
    for s in strides:
        t = time.perf_counter()
        y = refine_angles(noisy, model=model, stride=s).angles
        dt = time.perf_counter() - t
        out[str(s)] = {"mse_deg2": mse_deg2(y, clean), "angle_frames_per_s": round(noisy.size / dt)}
    return out


def inference_speed(model, n_seq=24, length=1500, stride=10):
    from jarfix.refine.windows import refine_angles

    rng = np.random.default_rng(0)
    x, _, _ = synth.generate(rng, n_seq * (length // 100), synth.SynthConfig.paper())
    x = x.reshape(n_seq, -1)
    refine_angles(x[:2], model=model, stride=stride)
    t = time.perf_counter()
    refine_angles(x, model=model, stride=stride)
    dt = time.perf_counter() - t
    return {
        "angle_frames_per_s": x.size / dt,
        "sequences": n_seq,
        "frames_per_sequence": x.shape[1],
        "stride": stride,
        "threads": torch.get_num_threads(),
    }


# --------------------------------------------------------------------------- training


def train(args):
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    ranges = synth.load_ranges()
    if args.init:  # fine-tune: the architecture and starting weights of an existing refiner
        model = jm.load(args.init, args.device).train()
        cfg = model.config
        args.window = cfg.window
    else:
        cfg = jm.RefinerConfig(window=args.window, hidden=args.hidden, heads=args.heads)
        model = jm.AngleRefiner(cfg).to(args.device)
    scfg = mixture_config(args.noise, args.window)
    scfg.p_persistent = args.persistent  # runs of constant-offset outliers
    # distillation: a smaller network also taught the outputs of a larger, shipped one
    teacher = jm.load(args.teacher, args.device).eval() if args.teacher else None
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    budget = args.max_minutes * 60  # the LR schedule follows the elapsed share of the time budget,
    # so a loaded machine trains fewer steps but still anneals (the card records the steps done)
    xv, ov, cv = synth.generate(args.seed + 2, 2000, scfg, ranges)
    xv_t, ov_t, cv_t = (torch.from_numpy(a.astype(np.float32)).to(args.device) for a in (xv, ov, cv))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0, seen, step, log = time.time(), 0, 0, []
    for step in range(1, args.steps + 1):
        frac = max((time.time() - t0) / budget, step / args.steps)
        if frac >= 1:
            break
        for g in opt.param_groups:  # linear warm-up (2 %), then cosine decay to 2 % of the peak
            g["lr"] = args.lr * min(1.0, frac / 0.02) * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * frac)))
        # most batches use the full window; some a shorter one (real tracks are often shorter than
        # the window: Penn Action median 57 frames), so the refiner can run short tracks as they are
        scfg.window = args.window if rng.random() < 0.7 else int(rng.integers(16, args.window))
        x, o, c = synth.generate(rng, args.batch, scfg, ranges)
        x, o, c = (torch.from_numpy(a.astype(np.float32)).to(args.device) for a in (x, o, c))
        pred = model(x, o)
        loss = torch.mean((pred - c) ** 2)
        if teacher is not None:
            with torch.no_grad():
                taught = teacher(x, o)
            loss = (1 - args.distill) * loss + args.distill * torch.mean((pred - taught) ** 2)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        seen += args.batch
        if step % args.log_every == 0 or step == args.steps:
            model.eval()
            with torch.inference_mode():
                val = torch.mean((model(xv_t, ov_t) - cv_t) ** 2).item() * RAD2
            model.train()
            el = time.time() - t0
            log.append({"step": step, "train_mse_deg2": loss.item() * RAD2, "val_mse_deg2": val, "s": round(el)})
            print(f"step {step} windows {seen} train {loss.item() * RAD2:.2f} val {val:.2f} deg² {el:.0f}s", flush=True)
            jm.save(model, out / f"{args.name}.pt")
    train_s = time.time() - t0
    jm.save(model, out / f"{args.name}.pt")
    scfg.window = args.window
    card = {
        "model": "BiGRU-Attention angle refiner (jarfix.refine.model.AngleRefiner)",
        "weights": f"{args.name}.pt (torch) and the same weights in {args.name}.npz for jarfix.refine.npmodel (CPU "
        "inference without torch)",
        "noise_model": args.noise,
        "initialised_from": Path(args.init).name if args.init else "random",
        "config": cfg.__dict__,
        "parameters": sum(p.numel() for p in model.parameters()),
        "input": "window of absolute limb angles in radians + observed flag; the model subtracts the "
        "median of the observed samples and predicts a residual correction",
        "synthetic_data": {
            **scfg.__dict__,
            "generated": "on the fly per batch, numpy Generator; 30 % of the batches use a window length "
            "drawn uniformly in [16, window)",
        },
        "training": {
            "seed": args.seed,
            "steps": seen // args.batch,
            "batch": args.batch,
            "train_windows": seen,
            "optimizer": (
                f"AdamW peak lr {args.lr}, warm-up + cosine over min(steps, time budget {args.max_minutes} min), "
                "grad clip 1.0, loss MSE (rad²)"
            ),
            "teacher": (
                {
                    "weights": Path(args.teacher).name,
                    "share_of_loss": args.distill,
                    "loss": "MSE to the teacher's output on the same windows",
                }
                if teacher is not None
                else None
            ),
            "train_seconds": round(train_s),
            "device": args.device,
            "cpu": platform.processor() or platform.machine(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "log": log,
            "scaled_down": "paper: 512,000 train / 128,000 test windows; here "
            f"{seen:,} on-the-fly train windows and {args.test_windows:,} test "
            "windows per test set, to fit 2 CPU cores",
        },
    }
    _card_path(args).write_text(json.dumps(card, indent=1) + "\n")
    return model, card


def _card_path(args) -> Path:
    return Path(args.out) / (jm.CARD_FILE if args.name == Path(jm.WEIGHTS_FILE).stem else f"{args.name}_card.json")


def evaluate(model, card, args):
    model.eval()
    syn = eval_synthetic(model, args.seed, args.test_windows, args.device, args.noise)
    card["test_synthetic"] = syn
    sg = (syn["savgol"]["window_length"], syn["savgol"]["polyorder"])
    try:
        card["test_real"] = eval_real(model, args.seed, sg, args.device)
        card["test_real"]["note"] = (
            "reference = real human-annotated limb angle tracks (fully annotated, "
            "unwrapped atan2 child-parent); input = reference + injected jitter/"
            "outliers as in training; whole tracks refined, stride 10"
        )
    except Exception as exc:  # data absent or refiner unavailable
        card["test_real"] = {"skipped": str(exc)}
    card["inference_speed"] = inference_speed(model)
    card["short_tracks"] = short_track_comparison(model, args.seed)
    card["strides"] = stride_comparison(model, args.seed)
    print(
        json.dumps(
            {k: card[k] for k in ("test_synthetic", "test_real", "inference_speed", "short_tracks", "strides")},
            indent=1,
        )
    )
    return card


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "jarfix" / "weights"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=100000)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--hidden", type=int, default=jm.RefinerConfig.hidden)
    ap.add_argument(
        "--heads", type=int, default=jm.RefinerConfig.heads, help="self-attention heads over the 2*hidden GRU features"
    )
    ap.add_argument("--window", type=int, default=100)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--max-minutes", type=float, default=35.0)
    ap.add_argument("--test-windows", type=int, default=20000)
    ap.add_argument("--log-every", type=int, default=100)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--noise",
        default="annotation",
        choices=("annotation", "detector"),
        help="noise model of the training windows (jarfix.research.training.synth)",
    )
    ap.add_argument("--init", help="fine-tune these weights (.pt) instead of starting from random ones")
    ap.add_argument(
        "--name",
        default=Path(jm.WEIGHTS_FILE).stem,
        help="weights file stem: NAME.pt, NAME.npz and the card NAME_card.json (refiner: model_card.json)",
    )
    ap.add_argument(
        "--persistent",
        type=float,
        default=0.0,
        help="share of training windows with runs of constant-offset outliers (synth.persistent_runs)",
    )
    ap.add_argument("--teacher", help="distil: also match this refiner's output (.pt) on every training window")
    ap.add_argument(
        "--distill",
        type=float,
        default=0.5,
        help="with --teacher: the teacher-matching term's share of the loss (the rest: the clean angles)",
    )
    ap.add_argument("--eval-only", action="store_true")
    ap.add_argument("--stats", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.device == "cuda" and not torch.cuda.is_available():
        args.device = "cpu"
    if args.stats:
        print(stats_table(args.seed))
        return
    out = Path(args.out)
    card_file = _card_path(args)
    if args.eval_only:
        model = jm.load(out / f"{args.name}.pt", args.device)
        card = json.loads(card_file.read_text())
    else:
        model, card = train(args)
    t = time.time()
    card = evaluate(model, card, args)
    card["eval_seconds"] = round(time.time() - t)
    card_file.write_text(json.dumps(card, indent=1) + "\n")


if __name__ == "__main__":
    main()
