"""The one training loop (training.runs.train_loop) with a toy family: the cosine schedule, the
stop signals (SIGINT, SIGTERM, SIGHUP) with a checkpoint and a bit-identical resume, the explosion
check that keeps the last good checkpoint, and the rows of losses.csv."""

from __future__ import annotations

import dataclasses
import os
import signal

import pytest
import torch

from throwing.errors import Interrupted, UserError
from training import runs


@dataclasses.dataclass(frozen=True)
class ToyConfig:
    name: str = "toy"
    lr: float = 0.1
    lr_final: float = 0.001
    seed: int = 0
    checkpoint_every: float = 1e9
    explode_threshold: float = 1e6


def toy_train(run_dir, total=12, resume=False, signal_at=None, sig=signal.SIGHUP, explode_at=None, written=None,
              config=ToyConfig()):
    """A one-parameter regression trained by train_loop; returns (run, weight)."""
    run = runs.Run(run_dir, {"config": dataclasses.asdict(config), "spec_fingerprint": "toy"},
                   ("step", "epoch", "loss", "lr", "seconds"), config).open(resume)
    torch.manual_seed(config.seed)
    net = torch.nn.Linear(1, 1)
    opt = torch.optim.SGD(net.parameters(), lr=config.lr)
    noise = torch.Generator().manual_seed(1)
    run.begin(noise, {"net": net, "opt": opt}, {"toy": True}, {"size": 0})

    def step(k):
        x = torch.randn(16, 1, generator=noise)
        loss = ((net(x) - 3 * x) ** 2).mean()
        if explode_at is not None and k == explode_at:
            loss = loss * float("nan")
        opt.zero_grad()
        loss.backward()
        if signal_at is not None and k == signal_at:
            os.kill(os.getpid(), sig)  # arrives now: the loop finishes this step, saves and stops
        return {"loss": float(loss.detach())}, opt.step

    def write_generator(path, k):
        runs.atomic_torch_save(path, {"weight": net.weight.detach().clone(), "step": k})
        if written is not None:
            written.append(k)

    loop = runs.Loop(step=step, write_generator=write_generator, plot=lambda path, rows: None,
                     schedule=(opt,), epoch=lambda k: k / 4)
    runs.train_loop(run, loop, total, progress=False)
    return run, float(net.weight.detach())


def test_rows_and_cosine_schedule(tmp_path):
    run, _ = toy_train(tmp_path / "a")
    col = runs.LossColumns(run.fields, run.rows)
    assert list(col["step"]) == list(range(1, 13))
    assert col["epoch"][3] == 1.0  # epoch = k / 4 after 4 steps
    lrs = list(col["lr"])
    assert lrs[0] == pytest.approx(0.1) and lrs == sorted(lrs, reverse=True)
    assert lrs[6] == pytest.approx(runs.cosine_lr(6, 12, 0.1, 0.001))
    assert (tmp_path / "a" / "state.pt").is_file() and (tmp_path / "a" / "generator.pt").is_file()
    assert (tmp_path / "a" / "losses.csv").read_text().splitlines()[0] == "step,epoch,loss,lr,seconds"


@pytest.mark.parametrize("sig", [s for s in (signal.SIGHUP, signal.SIGTERM, signal.SIGINT)],
                         ids=lambda s: signal.Signals(s).name)
def test_a_stop_signal_checkpoints_and_the_resumed_run_is_bit_identical(tmp_path, sig):
    _, straight = toy_train(tmp_path / "straight")
    with pytest.raises(Interrupted, match="interrupted at step 5/12"):
        toy_train(tmp_path / "cut", signal_at=4, sig=sig)
    assert runs.saved_step(tmp_path / "cut" / "state.pt") == 5
    run, resumed = toy_train(tmp_path / "cut", resume=True)
    assert run.step == 12 and resumed == straight  # the same bits as the run never stopped
    assert [r[0] for r in run.rows] == list(range(1, 13))


def test_a_nan_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path):
    written = []
    with pytest.raises(UserError, match=r"loss became NaN/inf at step 8; the last good checkpoint \(step None\)"):
        toy_train(tmp_path / "x", explode_at=7, written=written)
    assert written == []  # no checkpoint was due: nothing is saved over (the state is the last good one)


def test_checkpoint_cadence(tmp_path):
    """With checkpoint_every 0 every step saves; the generator is written with the step it holds."""
    written = []
    toy_train(tmp_path / "c", total=5, written=written, config=ToyConfig(checkpoint_every=0.0))
    assert written == [1, 2, 3, 4, 5, 5]  # after each step, and once more at the end
    assert runs.saved_step(tmp_path / "c" / "state.pt") == 5


def test_a_config_is_saved_in_the_order_of_every_shipped_config_json():
    """The families' configs share a base (training.run_config.RunConfig) but are saved in their own
    order: each shipped checkpoint's config.json lists its fields in that order (the files of a run
    stay the same bytes), and each loads back into its family's config."""
    import json
    from pathlib import Path

    from training import cgan, corrector, flow, surrogate
    from training.run_config import RunConfig, saved_dict, saved_order

    family = {"cwgan-gp": cgan.TrainConfig, "flow": flow.FlowConfig, "corrected": corrector.CorrectorConfig,
              "surrogate": surrogate.SurrogateConfig}
    shipped = sorted((Path(cgan.__file__).parent / "checkpoints").glob("*/config.json"))
    assert shipped
    for path in shipped:
        saved = json.loads(path.read_text())
        cls = family[saved.get("family", "cwgan-gp")]
        assert issubclass(cls, RunConfig)
        keys = list(saved["config"])
        assert [k for k in saved_order(cls) if k in keys] == keys, path
        config = cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in saved["config"].items()})
        assert {k: v for k, v in config.to_dict().items() if k in keys} == {
            k: tuple(v) if isinstance(v, list) else v for k, v in saved["config"].items()}
    assert list(ToyConfig().__dataclass_fields__) == list(saved_dict(ToyConfig()))
