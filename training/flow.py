"""A second generator family, beyond the paper: a conditional normalizing flow p(x | p_g).

One file, read top to bottom (CleanRL style): config, model, training loop, generator.

Model: a neural spline flow (zuko ``NSF``: monotonic rational-quadratic splines whose knots come
from masked MLPs; with ``passes = 2`` each transform is a coupling layer, fast in both
directions) over the standardised motion s = (x - mean) / std (33-D), conditioned on the
normalised target c = 2 (p_g - lo) / (hi - lo) - 1. Trained by maximum likelihood on the same
dataset as the cWGAN-GP: the negative log-likelihood punishes every data throw the model
leaves out, so it covers the data's modes by construction (the GAN can drop them).

Accuracy (beyond plain likelihood, config flags; 0 = off): after ``sample_start`` of the steps,
samples x = f^-1(e; c), e ~ N(0, I), are drawn with gradients and penalised by
(a) ``consistency_weight`` x E[max(|x_land(x) - p_g| - slack p_g, 0)] through the differentiable
analytic simulator (:class:`throwing.torchsim.TorchSim`), and (b) ``validity_weight`` x the
hinge penalties on Table I, contact at t = 0 and release. The data satisfy both exactly, so
unlike the adversarial loss they do not pull against the likelihood: they only thin the
model's density off the (codimension-1) manifold of throws that land on p_g.

Latent: the generator interface's z ~ U[-1, 1]^33 is mapped to the flow's base by the inverse
normal CDF, e = T Phi^-1((z + 1) / 2) (T = the checkpoint's ``temperature``), so that
G(z, p_g) with uniform z is a sample of the flow and the paper's tanh-bounded CMA-ES works
unchanged.

Shapes: N motions; x (N, 33) = theta_init (N, 3) + weights (N, 3 J) flattened.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC, TaskSpec

from . import runs
from .generators import Generator, pick_device
from .run_config import RunConfig
from .sample_terms import landing_terms, ramp
from .train_data import EpochBatches, load_training_data

FAMILY = "flow"
CHECKPOINT_FORMAT = 1
#: |z| is clipped to 1 - Z_CLIP before the inverse normal CDF (finite base points; |e| <= 5.3).
Z_CLIP = 1e-7
#: State-dict keys of the hypernetworks' masks (rebuilt from the architecture on load).
MASK_SUFFIX = ".mask"


# ====================================================================== 1. config
@dataclass(frozen=True)
class FlowConfig(RunConfig):
    """Hyperparameters of one flow training run (all of them, with ``seed``, ``checkpoint_every`` and
    ``explode_threshold`` from :class:`training.run_config.RunConfig`; stored in RUN_DIR/config.json)."""

    name: str = "flow"
    """Name of the config."""
    transforms: int = 6
    """Number of spline transforms (layers) of the flow."""
    hidden: int = 256
    """Width of the hidden layers of each transform's hypernetwork."""
    depth: int = 2
    """Hidden layers per hypernetwork."""
    bins: int = 8
    """Bins of each rational-quadratic spline."""
    passes: int = 2
    """Passes of each masked transform: 2 = coupling (one network call in either direction);
    0 = fully autoregressive (33 calls to sample)."""
    epochs: float = 40.0
    """Passes over the training set. Steps = floor(epochs * N / batch_size)."""
    batch_size: int = 1024
    """Data throws per step (likelihood term)."""
    lr: float = 1e-3
    """Adam learning rate at the start; cosine decay to ``lr_final``."""
    lr_final: float = 1e-5
    """Learning rate at the last step."""
    grad_clip: float = 5.0
    """Clip of the gradient's global norm (flows spike early without it)."""
    sample_start: float = 0.5
    """The sample terms (consistency, validity) are off for this fraction of the steps (pure
    maximum likelihood), then ramp in linearly over ``sample_warmup``."""
    sample_warmup: float = 0.1
    """Fraction of the steps over which the sample terms ramp in."""
    sample_batch: int = 256
    """Generated throws per step for the sample terms."""
    consistency_weight: float = 0.0
    """Weight of E[max(|x_land - p_g| - slack p_g, 0)] [per metre] on samples (0 = pure likelihood)."""
    consistency_slack: float = 0.0
    """Hinge slack of the consistency term, as a fraction of the target."""
    anchor_noise: float = 0.0
    """0: the sample terms draw e ~ N(0, T^2 I) (what the generator samples). > 0: they are taken at
    *data-anchored* base points e = f(x_i; c_i) + anchor_noise * N(0, I) around the batch's data
    throws (mapped to the base by the flow) and judged against the data throw's own target c_i:
    the terms then measure how thick the flow is around each data throw, weighted as the data
    weight its modes, so they cannot lower themselves by moving mass off the hard modes."""
    consistency_normalise: bool = False
    """Divide each sample's (hinged) landing error by the norm of the landing's gradient with respect
    to the standardised motion (not differentiated): the term becomes the distance to the manifold
    of throws landing on p_g, in standard deviations of the data, so throws whose landing is more
    sensitive to the motion are not pushed harder (and the flow does not move its mass off them)."""
    validity_weight: float = 0.0
    """Weight of the hinge penalties on Table I, contact at t = 0 and release, on samples."""
    validity_slack: float = 0.02
    """Safety margin of those hinges, as a fraction of each limit's range."""
    temperature: float = 1.0
    """Scale T of the base sample at generation, e = T Phi^-1((z + 1) / 2) (1 = the flow itself;
    < 1 trades the flow's tails for accuracy and validity). Generation only: training draws its
    samples at T = 1. Stored in the checkpoint."""
    dataset_size_hint: int | None = None
    """The dataset size this config was designed for (informational)."""

    def architecture(self, spec: TaskSpec = DEFAULT_SPEC) -> dict:
        return {"features": spec.motion_dim, "context": 1, "transforms": self.transforms, "hidden": self.hidden,
                "depth": self.depth, "bins": self.bins, "passes": self.passes, "latent_dim": spec.motion_dim}


_COMMON = dict(transforms=6, hidden=256, depth=2, batch_size=512, epochs=11.0, sample_start=0.4, sample_warmup=0.1,
               validity_weight=5.0, validity_slack=0.01, dataset_size_hint=282_500)
CONFIGS = {
    # The shipped `flow` (the base of the default flow-surrogate): maximum likelihood, then consistency and validity around the data throws
    # (anchor_noise), generated at temperature 0.7 (docs/generators.md, "A conditional normalizing flow").
    "flow": FlowConfig(name="flow", anchor_noise=0.3, consistency_weight=20.0, temperature=0.7, **_COMMON),
    # The recipes measured beside it (docs/generators.md, "Recipes tried"):
    # sample terms on e ~ N(0, I) (what the generator samples): they move mass off the hard modes;
    "flow-global": FlowConfig(name="flow-global", consistency_weight=20.0, **_COMMON),
    # the same, the landing error divided by its gradient's norm (a distance in motion space);
    "flow-normalised": FlowConfig(name="flow-normalised", consistency_weight=6.0, consistency_normalise=True,
                                  **_COMMON),
    # anchored, consistency twice as strong, wider neighbourhoods: accurate, but it collapses;
    "flow-anchored-strong": FlowConfig(name="flow-anchored-strong", anchor_noise=0.5, consistency_weight=40.0,
                                       **_COMMON),
    # the shipped recipe with 3.6x the budget (40 epochs): does a longer likelihood phase thin the
    # flow around the data without losing the rare modes? (docs/generators.md, "Recipes tried")
    "flow-long": FlowConfig(name="flow-long", anchor_noise=0.3, consistency_weight=20.0, temperature=0.7,
                            **dict(_COMMON, epochs=40.0)),
    # maximum likelihood only (the family's own baseline), same budget.
    "flow-mle": FlowConfig(name="flow-mle", **{k: v for k, v in _COMMON.items()
                                               if k not in ("validity_weight", "validity_slack")}),
    # A small budget for smoke runs and tests of the plumbing.
    "flow-quick": FlowConfig(name="flow-quick", transforms=3, hidden=64, epochs=2, batch_size=256,
                             consistency_weight=20.0, validity_weight=5.0),
}
DEFAULT_CONFIG = "flow"
#: The losses of a step, by their columns in losses.csv.
LOSSES = ("loss", "nll", "consistency", "validity")
CSV_FIELDS = ("step", "epoch", *LOSSES, "lr", "seconds")


# ====================================================================== 2. model
def build_flow(arch: dict):
    """The zuko NSF for an architecture dict (see FlowConfig.architecture)."""
    import zuko

    passes = int(arch["passes"]) or None
    return zuko.flows.NSF(int(arch["features"]), int(arch["context"]), transforms=int(arch["transforms"]),
                          bins=int(arch["bins"]), hidden_features=(int(arch["hidden"]),) * int(arch["depth"]),
                          passes=passes)


def base_from_uniform(z, temperature=1.0):
    """z in [-1, 1] (any shape, torch) -> e = T Phi^-1((z + 1) / 2), the flow's base point."""
    import torch

    u = (z.clamp(-1 + Z_CLIP, 1 - Z_CLIP) + 1) / 2
    return temperature * math.sqrt(2.0) * torch.erfinv(2 * u - 1)


class FlowModule:
    """The flow with its normalisation: condition(p_g), sample_standardised(e, p_g), to_motion(s)."""

    def __init__(self, flow, mean, std, target_range, device="cpu"):
        import torch

        self.flow = flow
        t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32, device=device)
        self.mean, self.std, self.target_range = t(mean), t(std), t(target_range)

    def condition(self, target):
        lo, hi = self.target_range[0], self.target_range[1]
        return (2 * (target.reshape(-1, 1) - lo) / (hi - lo) - 1).to(self.mean.dtype)

    def sample_standardised(self, e, target):
        """Base points e (N, 33) -> standardised motions s (N, 33), differentiable."""
        return self.flow(self.condition(target)).transform.inv(e)

    def to_motion(self, s):
        return self.mean + s * self.std

    def log_prob(self, s, target):
        return self.flow(self.condition(target)).log_prob(s)


# ====================================================================== 3. training
def train(data_path, run_dir, config: FlowConfig, resume=False, device="cpu", spec: TaskSpec = DEFAULT_SPEC,
          progress=True, max_steps=None, evaluate_after=True, logdir=None):
    """Train a conditional flow on a dataset file; writes RUN_DIR (see training.runs). Returns a summary.

    max_steps: stop (with a checkpoint) after this many steps in this call (the run is resumable).
    """
    x, landing, dmeta = load_training_data(data_path, spec, config.batch_size)
    key = runs.run_key(config, spec, x, landing, family=FAMILY)
    dev = pick_device(device)
    run = runs.Run(run_dir, key, CSV_FIELDS, config).open(resume)
    fl = FlowTraining(config, spec, x, dev)
    run.begin(fl.noise, {"flow": fl.model.flow, "opt": fl.opt}, run.record(fl.arch, data_path, dev, family=FAMILY),
              dmeta)
    fl.prepare(x, landing)
    loop = runs.Loop(
        step=fl.step, write_generator=fl.write_generator, plot=lambda path, rows: plot_losses(path, rows, config),
        schedule=(fl.opt,), epoch=lambda k: k / fl.batches.per_epoch,
        postfix=lambda v, _: dict(nll=f"{v['nll']:.2f}", cons=f"{v['consistency'] * 100:.2f}cm",
                                  val=f"{v['validity']:.3f}"),
        heldout=(fl.heldout, lambda: fl.heldout.measure(fl.heldout_motions)), shown=lambda v: f"nll={v['nll']:.3g}")
    runs.train_loop(run, loop, fl.total, max_steps, progress, logdir)
    return runs.summary(run.dir, FAMILY, config, run.step, fl.total, run.elapsed, evaluate_after, spec, device)


class FlowTraining:
    """The state of one flow run: the normalisation, the flow and its optimiser, the noise generator
    and (after :meth:`prepare`) the data as tensors; :meth:`step` is one step.

    Made in the order the run's random draws need: the flow right after
    ``torch.manual_seed(config.seed)``, then the noise generator (seeded ``seed + 1``).
    """

    def __init__(self, config: FlowConfig, spec: TaskSpec, x, dev):
        import torch

        from throwing.torchsim import TorchSim

        self.config, self.spec, self.dev = config, spec, dev
        self.mean, self.std = x.mean(0), np.maximum(x.std(0), 1e-6)
        self.lo, self.hi = runs.data_ranges(x)
        self.arch = config.architecture(spec)
        torch.manual_seed(config.seed)
        self.model = FlowModule(build_flow(self.arch).to(dev), self.mean, self.std, spec.target_range, dev)
        self.params = list(self.model.flow.parameters())
        self.opt = torch.optim.Adam(self.params, lr=config.lr)
        self.noise = torch.Generator(device=dev).manual_seed(config.seed + 1)
        self.sim = TorchSim(spec, device=dev)

    def prepare(self, x, landing):
        """The data on the device (standardised motions, landings), the batches, the steps and the
        held-out base points."""
        import torch

        config, dev = self.config, self.dev
        self.s_all = torch.as_tensor((x - self.mean) / self.std, dtype=torch.float32, device=dev)
        self.land_all = torch.as_tensor(landing, dtype=torch.float32, device=dev)
        self.batches = EpochBatches(len(x), config.batch_size, config.seed, dev)
        self.total = config.total_steps(len(x))
        self.heldout = runs.HeldOut(self.spec)
        self.e_heldout = torch.as_tensor(np.random.default_rng([config.seed, 2]).standard_normal(
            (len(self.heldout.targets), self.spec.motion_dim)), dtype=torch.float32, device=dev)

    def step(self, k):
        """Step `k`: the negative log-likelihood of the next batch plus the sample terms (ramped in
        after ``sample_start``); ({loss column: value}, the clipped optimiser step)."""
        import torch

        config = self.config
        idx = self.batches(k)
        # zuko's log_prob, step by step, to keep the base points of the data throws.
        dist = self.model.flow(self.model.condition(self.land_all[idx]))
        e_data, ladj = dist.transform.call_and_ladj(self.s_all[idx])
        nll = -(dist.base.log_prob(e_data) + ladj).mean()
        cons = val = torch.zeros((), device=self.dev)
        w = ramp(k, config.sample_start, config.sample_warmup, self.total)
        if (config.consistency_weight > 0 or config.validity_weight > 0) and w > 0:
            cons, val = self.sample_terms(idx, e_data)
        loss = nll + w * (config.consistency_weight * cons + config.validity_weight * val)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        losses = {name: float(v.detach()) for name, v in zip(LOSSES, (loss, nll, cons, val))}
        return losses, runs.clipped_step(self.opt, self.params, self.config.grad_clip)

    def sample_terms(self, idx, e_data):
        """(consistency, validity) of samples drawn with gradients: around the batch's data throws
        (their base points `e_data` plus ``anchor_noise``) or at e ~ N(0, I) for uniform targets."""
        import torch

        config, spec, dev = self.config, self.spec, self.dev
        m = min(config.sample_batch, len(idx))
        if config.anchor_noise > 0:
            target = self.land_all[idx[:m]]
            e = e_data[:m].detach() + config.anchor_noise * torch.randn(m, spec.motion_dim, generator=self.noise,
                                                                        device=dev)
        else:
            tlo, thi = spec.target_range
            target = tlo + (thi - tlo) * torch.rand(m, generator=self.noise, device=dev)
            e = torch.randn(m, spec.motion_dim, generator=self.noise, device=dev)
        sm = self.model.sample_standardised(e, target)
        xm = self.model.to_motion(sm)
        nj = spec.n_joints
        out = self.sim(xm[:, :nj], xm[:, nj:].reshape(m, nj, -1))
        return landing_terms(self.sim, out, target, config.consistency_slack, config.validity_slack,
                             sm if config.consistency_normalise else None, min_norm=1e-3)

    def heldout_motions(self, targets):
        """The flow's motions (theta_init, weights) for `targets` from the fixed held-out base points."""
        import torch

        nj = self.spec.n_joints
        with torch.no_grad():
            t = torch.as_tensor(targets, dtype=torch.float32, device=self.dev)
            xm = self.model.to_motion(self.model.sample_standardised(self.e_heldout, t)).cpu().numpy()
        return xm[:, :nj], xm[:, nj:].reshape(len(xm), nj, -1)

    def write_generator(self, path, k):
        """generator.pt after `k` steps."""
        save_generator(path, self.model.flow, self.arch, self.mean, self.std, self.lo, self.hi, self.spec.target_range,
                       self.spec, self.config, k, self.total)


def save_generator(path, flow, arch, mean, std, lo, hi, target_range, spec, config, step, total):
    obj = runs.generator_checkpoint(FAMILY, CHECKPOINT_FORMAT, spec, arch, flow, config, step, total,
                                    mean=np.asarray(mean).tolist(), std=np.asarray(std).tolist(),
                                    lo=np.asarray(lo).tolist(), hi=np.asarray(hi).tolist(),
                                    target_range=list(target_range), temperature=float(config.temperature))
    # The masks of the masked MLPs follow from the architecture: they are rebuilt, not shipped.
    obj["state_dict"] = {k: v for k, v in obj["state_dict"].items() if not k.endswith(MASK_SUFFIX)}
    runs.atomic_torch_save(path, obj)


def draw_losses(col, s, smooth, axes, config):
    """Negative log-likelihood and the sample terms per step (smoothed)."""
    axes[0].plot(s, smooth(col["nll"]), label="negative log-likelihood (standardised motion)")
    axes[0].set(xlabel="step", ylabel="nats per throw", title=f"Training loss ({config.name})")
    axes[0].legend()
    if col["consistency"].any() or col["validity"].any():
        axes[1].plot(s, smooth(col["consistency"]), label="consistency |x_land - p_g| [m] (samples)")
        axes[1].plot(s, smooth(col["validity"]), label="validity hinge (samples)")
        axes[1].set(yscale="log")
        axes[1].legend()
    axes[1].set(xlabel="step", title="Sample terms")


plot_losses = runs.loss_plot(CSV_FIELDS, draw_losses)


# ====================================================================== 4. the generator interface
class FlowGenerator(Generator):
    """A trained flow behind :class:`training.generators.Generator` (latent_dim = 33)."""

    family = FAMILY
    HAS_TEMPERATURE = True

    def __init__(self, model: FlowModule, meta, path, device, spec: TaskSpec = DEFAULT_SPEC, *,
                 temperature: float | None = None, **options):
        """temperature: the scale of the base sample (None: the checkpoint's own, else 1)."""
        from .flow_sampler import fast_inverse_for

        super().__init__(meta, path, device, spec, temperature=float(meta.get("temperature", 1.0))
                         if temperature is None else temperature, **options)
        self.model = model
        # Generation needs no gradient: the fast inverse (training/flow_sampler.py), zuko's otherwise.
        self.fast_inverse = fast_inverse_for(model.flow)

    def motion_vectors(self, z, target):
        import torch

        with torch.no_grad():
            zt = torch.as_tensor(z, dtype=torch.float32, device=self.device)
            tt = torch.as_tensor(target, dtype=torch.float32, device=self.device)
            e = base_from_uniform(zt, self.temperature)
            if self.fast_inverse is not None:
                s = self.fast_inverse(e, self.model.condition(tt.reshape(-1).expand(len(e))))
            else:
                s = self.model.sample_standardised(e, tt)
            return self.model.to_motion(s).cpu().numpy().astype(np.float64)

    def torch_motions(self, z, target):
        import torch

        e = base_from_uniform(z.to(torch.float32), self.temperature)
        return self.model.to_motion(self.model.sample_standardised(e, target.to(torch.float32)))


def from_checkpoint(obj: dict, path, device, spec: TaskSpec = DEFAULT_SPEC, **options) -> FlowGenerator:
    """A :class:`FlowGenerator` from a checked checkpoint dict (the family's loader in
    :data:`training.generators.FAMILIES`); `options`: :attr:`Generator.OPTIONS`."""
    if obj.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"checkpoint {path} has format {obj.get('format')}, this code reads {CHECKPOINT_FORMAT}")
    arch = obj.get("architecture")
    if not isinstance(arch, dict) or arch.get("features") != spec.motion_dim:
        got = arch.get("features") if isinstance(arch, dict) else None
        raise UserError(f"checkpoint {path}: features {got} != the spec's motion_dim {spec.motion_dim}")
    try:
        flow = build_flow(arch)
        missing, unexpected = flow.load_state_dict(obj["state_dict"], strict=False)
        if unexpected or any(not k.endswith(MASK_SUFFIX) for k in missing):
            raise ValueError(f"{len(missing)} missing and {len(unexpected)} unexpected weights")
        mean, std = np.asarray(obj["mean"], dtype=np.float64), np.asarray(obj["std"], dtype=np.float64)
        if mean.shape != (spec.motion_dim,) or std.shape != (spec.motion_dim,) or not (std > 0).all():
            raise ValueError("normalisation")
        temperature = float(obj.get("temperature", 1.0))
        if not (math.isfinite(temperature) and temperature > 0):
            raise ValueError("temperature")
    except Exception as e:  # noqa: BLE001
        raise UserError(f"checkpoint {path}: weights do not match its architecture {arch} "
                        f"({e.__class__.__name__})") from None
    model = FlowModule(flow.to(device).eval(), mean, std, obj["target_range"], device)
    meta = {k: v for k, v in obj.items() if k != "state_dict"}
    meta["latent_dim"] = int(spec.motion_dim)
    gen = FlowGenerator(model, meta, path, device, spec, **options)
    # The first pass through a loaded flow costs ~0.4 s of one-off set-up in torch and zuko; it is
    # part of loading, so that a search's timing measures the search (each later call of 64 ~30 ms).
    gen.motion_vectors(np.zeros((2, gen.latent_dim)), np.full(2, gen.target_range[0]))
    return gen
