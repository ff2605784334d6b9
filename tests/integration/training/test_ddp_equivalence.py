"""DDP on the CPU (2 processes over gloo) against 1 process with the same effective batch.

Same config, same seed, the tiny object set (8 training items): 1 process with batch 8 against
``trainer=ddp_cpu`` (``trainer=ddp`` on 2 CPU processes) with batch 4 per process, 3 epochs of
one step each. Each step then sees the same 8 items either way (DDP averages the two halves'
gradients), and the subsample of each item is the same (every label point is used and the
losses and the PointNet encoder do not depend on the point order), so the runs must agree up
to float rounding. Measured on the tiny set: train/loss equal to 1e-7 relative after 3 steps,
weights to 5e-7 absolute, val/test metrics (torchmetrics sums synced over the processes;
val/loss with sync_dist) to 1e-7; the test asserts TOL_REL = 1e-5 and TOL_WEIGHTS = 1e-5.

That holds while the Chamfer gate is closed (here: every sample is still above theta_chamfer,
checked): the grasp terms are means over the gated samples of a process's batch, so with the
gate partly open DDP weights the samples of a process with fewer gated ones more than one
process would (``loss.gate=false``: 5e-4 relative after 3 steps, also checked, TOL_GATED = 2e-3).

``ddp_spawn`` (the strategy of ``trainer=ddp`` and ``ddp_cpu``: fresh interpreters, ~30 s) is
the default-run check. ``ddp_fork`` (processes forked from this one) runs in seconds but only
with ``-m slow``: forked from a pytest process whose torch thread pools earlier tests started,
its children can deadlock (they hung a full CI run). Both have the same gradient all-reduce,
samplers and metric syncs.
"""

from __future__ import annotations

import multiprocessing
from pathlib import Path

import pytest
import torch

from scenegrasp.config import compose_config
from scenegrasp.training.loggers import read_metrics_csv
from scenegrasp.training.train import train_shapegrasp

TOL_REL = 1e-5
TOL_WEIGHTS = 1e-5
# Average precision is a step function of the ranking: two probabilities 1e-7 apart (batch 8
# vs 4 per process) that swap order move it by ~1e-5 (torchmetrics 1.9: 2.4e-5 relative on
# this set). A missing sync or a lost half of the points moves it by 1e-2 and more.
TOL_RANK = 1e-4
TOL_GATED = 2e-3
EPOCHS = 3

pytestmark = pytest.mark.usefixtures("clean_run_env")


def _tolerance(key: str) -> float:
    return TOL_RANK if "gs_ap" in key else TOL_REL


def _train(root: Path, run_dir: Path, *overrides: str) -> dict:
    cfg = compose_config(
        "train_shapegrasp",
        ["experiment=stage1_tiny", "trainer=cpu", f"data.root={root}", "data.n_points=128",
         "model.model_config.n_points=128", "scale_figure.enabled=false",
         f"trainer.max_epochs={EPOCHS}", *overrides],
        output_dir=run_dir,
    )  # fmt: skip
    summary = train_shapegrasp(cfg)
    rows = read_metrics_csv(run_dir / "csv" / "metrics.csv")
    return {
        "summary": summary,
        "train": {int(r["step"]): float(r["train/loss"]) for r in rows if r.get("train/loss")},
        "gate": [float(r["train/gate_fraction"]) for r in rows if r.get("train/gate_fraction")],
        "val": [
            {k: float(v) for k, v in r.items() if k.startswith("val/") and v}
            for r in rows
            if r.get("val/chamfer")
        ],
        "weights": torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)[
            "state_dict"
        ],
    }


def _ddp(root: Path, run_dir: Path, strategy: str, *overrides: str) -> dict:
    return _train(root, run_dir, "trainer=ddp_cpu", f"trainer.strategy={strategy}",
                  "data.batch_size=4", *overrides)  # fmt: skip


@pytest.fixture(scope="module")
def one_process(tiny_object_set, tmp_path_factory) -> dict:
    return _train(tiny_object_set, tmp_path_factory.mktemp("one"), "data.batch_size=8")


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-12)


fork_only = pytest.mark.skipif(
    "fork" not in multiprocessing.get_all_start_methods(), reason="no fork on this platform"
)


# ddp_spawn (fresh interpreters) in the default run: forking this pytest process after earlier
# tests have started torch's thread pools can deadlock the children (it hung a full CI run), so
# ddp_fork runs only with -m slow, where it is useful as a quick check of a single file.
@pytest.mark.parametrize(
    "strategy",
    [pytest.param("ddp_spawn"), pytest.param("ddp_fork", marks=[fork_only, pytest.mark.slow])],
)
def test_two_processes_match_one_with_the_same_effective_batch(
    strategy, one_process, tiny_object_set, tmp_path
):
    two = _ddp(tiny_object_set, tmp_path / "two", strategy)
    one = one_process
    assert two["summary"]["global_step"] == one["summary"]["global_step"] == EPOCHS
    assert set(one["gate"]) == set(two["gate"]) == {0.0}  # the premise: the gate stays closed
    # the training loss of every step (synced over the processes under DDP)
    assert sorted(two["train"]) == sorted(one["train"]) == list(range(EPOCHS))
    for step, loss in one["train"].items():
        assert _rel(loss, two["train"][step]) < TOL_REL, (step, loss, two["train"][step])
    # the weights after N steps
    for name, value in one["weights"].items():
        diff = (value - two["weights"][name]).abs().max().item()
        assert diff < TOL_WEIGHTS, (name, diff)
    # validation (2 of the 4 val items per process) reduced over both: the full-set values
    assert len(one["val"]) == len(two["val"]) == EPOCHS
    for a, b in zip(one["val"], two["val"]):
        assert a.keys() == b.keys() and "val/chamfer/mug" in a
        for key in a:
            assert _rel(a[key], b[key]) < _tolerance(key), (key, a[key], b[key])
    # the test of the best checkpoint
    t1, t2 = one["summary"]["test"], two["summary"]["test"]
    assert t1.keys() == t2.keys()
    for key, value in t1.items():
        assert value is None or _rel(value, t2[key]) < _tolerance(key), (key, value, t2[key])


@pytest.mark.slow  # two spawned processes: ~30 s
def test_with_the_gate_open_ddp_weights_samples_per_process(tiny_object_set, tmp_path):
    """loss.gate=false: the grasp terms are means over each process's samples with labels, so
    the DDP loss drifts from the 1-process one, slightly (TOL_GATED)."""
    one = _train(tiny_object_set, tmp_path / "one", "data.batch_size=8", "loss.gate=false")
    two = _ddp(tiny_object_set, tmp_path / "two", "ddp_spawn", "loss.gate=false")
    assert one["train"][0] == pytest.approx(two["train"][0], rel=1e-6)  # same start
    drift = [_rel(one["train"][s], two["train"][s]) for s in range(1, EPOCHS)]
    assert max(drift) < TOL_GATED, drift
