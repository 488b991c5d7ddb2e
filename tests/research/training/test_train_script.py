"""scripts/train.py's distillation option: the teacher's term is what the loss says."""

import argparse
import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]


def _train_module():
    spec = importlib.util.spec_from_file_location("train_script", ROOT / "scripts" / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _args(out: Path, **changes) -> argparse.Namespace:
    args = dict(
        out=str(out),
        seed=0,
        steps=2,
        batch=8,
        hidden=32,
        heads=2,
        window=100,
        lr=0.0,
        max_minutes=5.0,
        test_windows=10,
        log_every=1,
        device="cpu",
        threads=1,
        noise="annotation",
        init=None,
        name="student",
        persistent=0.0,
        teacher=None,
        distill=0.5,
    )
    args.update(changes)
    return argparse.Namespace(**args)


@pytest.mark.parametrize("distill", [1.0, 0.0])
def test_a_student_that_is_its_teacher_has_no_teacher_loss(tmp_path, distill):
    pytest.importorskip("torch")
    train = _train_module()
    shipped = ROOT / "jarfix" / "weights" / "refiner.pt"
    # lr 0: the student stays the shipped network, so only the clean-angle term can be non-zero
    _, card = train.train(_args(tmp_path, init=str(shipped), teacher=str(shipped), distill=distill))
    losses = [row["train_mse_deg2"] for row in card["training"]["log"]]
    assert card["training"]["teacher"]["share_of_loss"] == distill
    if distill == 1.0:
        assert max(losses) < 1e-6
    else:
        assert min(losses) > 1.0  # against the clean angles the shipped network is not exact
    assert json.loads((tmp_path / "student_card.json").read_text())["training"]["teacher"]["weights"] == "refiner.pt"
